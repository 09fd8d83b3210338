// Soak: the frame loop the CLI runs (run_frames), with the render command's work per frame
// (an image written atomically, a stats row), for 1000 frames of a small exploding scene under
// every policy. Memory must not grow with the frame count: the resident set at frame 1000 is
// within 5% of frame 100, by which point every cache and pool has reached its working size.
#include <catch2/catch.hpp>
#include <fstream>
#include <string>

#include "app/frame_loop.h"
#include "io/image_io.h"
#include "io/sequence.h"
#include "io/stats.h"
#include "test_support.h"

using namespace drtest;

namespace {

// AddressSanitizer holds freed memory in quarantine (up to 256 MB), so the resident set grows by
// design under it; there LeakSanitizer, run at exit, is the memory check.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kRssMeaningful = false;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kRssMeaningful = false;
#else
constexpr bool kRssMeaningful = true;
#endif
#else
constexpr bool kRssMeaningful = true;
#endif

// VmRSS of this process in kB, from /proc (what `ps` and the kernel's OOM killer see).
long resident_kb() {
    std::ifstream status("/proc/self/status");
    for (std::string key; status >> key;) {
        if (key == "VmRSS:") {
            long kb = 0;
            status >> kb;
            return kb;
        }
        status.ignore(1 << 20, '\n');
    }
    FAIL("no VmRSS line in /proc/self/status");
    return 0;
}

// 320 triangles bursting apart and falling, a ground box, a sun: every tree degrades each frame.
const char* kExplodingScene = R"(frames = { count = 1000, fps = 24 }
output = { pattern = "unused.####.png", width = 12, height = 9, samples = 1 }
camera = { fov = 50, from = [0, 1, 4], at = [0, 0.5, 0] }
[[lights]]
type = "direct"
direction = [1, 2, 1]
[[meshes]]
name = "burst"
icosphere = { level = 2, radius = 0.5 }
deform = [{ type = "explode", speed = 0.4, spin = 4, gravity = 0.3, seed = 3 }]
[[instances]]
mesh = "burst"
translate = [0, 0.6, 0]
[[meshes]]
name = "ground"
box = [4, 0.05, 4]
)";

}  // namespace

TEST_CASE("soak: 1000 frames of an exploding scene keep memory flat under every policy", "[soak]") {
    TempDir dir;
    const std::string seq_path = dir.write("explode.toml", kExplodingScene);
    const std::string frame_path = dir.file("frame.png");
    std::vector<int> frames(1000);
    for (int f = 0; f < 1000; ++f) frames[size_t(f)] = f;
    for (const char* spelling :
         {"refit", "rebuild", "every:10", "volume:1.5", "sah:1.3", "auto", "volume:1.5+every:20"}) {
        INFO("policy " << spelling);
        dr::Sequence seq = dr::load_sequence(seq_path);
        dr::StatsWriter stats(dir.file("stats.csv"));
        long rss_at_100 = 0, rss_at_1000 = 0;
        int seen = 0;
        const dr::app::LoopTotals totals =
            dr::app::run_frames(seq, dr::RebuildPolicy::parse(spelling), frames, {},
                                [&](const dr::app::FrameOutput& out) {
                                    dr::write_image(out.image, frame_path);
                                    stats.add(out.row);
                                    ++seen;
                                    if (seen == 100) rss_at_100 = resident_kb();
                                    if (seen == 1000) rss_at_1000 = resident_kb();
                                });
        stats.close();
        REQUIRE(totals.frames == 1000);
        INFO("VmRSS at frame 100: " << rss_at_100 << " kB, at frame 1000: " << rss_at_1000
                                    << " kB");
        if (kRssMeaningful) CHECK(std::abs(rss_at_1000 - rss_at_100) <= rss_at_100 / 20);
    }
}
