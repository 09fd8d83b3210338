// Render farms: how `--chunk K/N` splits frames (a property test over many splits against a
// brute-force oracle), chunked renders from the CLI, `verify` naming the chunks to resubmit, and
// `plan`'s chunk table. The real Slurm cluster test is tests/slurm/test_slurm_array.sh.
#include <catch2/catch.hpp>
#include <regex>

#include "base/chunks.h"

#include "render_support.h"

using namespace drtest;

namespace {

constexpr int kW = 32, kH = 24;

std::string small_sequence(int frames) {
    return animated_sequence("pattern = \"out/f.####.png\"\nwidth = " + std::to_string(kW) +
                                 "\nheight = " + std::to_string(kH) + "\nsamples = 1",
                             frames);
}

std::vector<std::string> frame_files(int first, int last) {
    std::vector<std::string> v;
    for (int f = first; f <= last; ++f) v.push_back(frame_name("f", f, ".png"));
    return v;
}

}  // namespace

TEST_CASE("chunks: every item lands in exactly one chunk, in order, sizes within one", "[farm]") {
    for (int count = 1; count <= 120; ++count)
        for (int n = 1; n <= count; ++n) {
            INFO(count << " items in " << n << " chunks");
            // The oracle: which chunk claims each item, found by asking every chunk.
            std::vector<int> owner(size_t(count), -1), owners(size_t(count), 0);
            int smallest = count, largest = 0, next = 0;
            for (int k = 0; k < n; ++k) {
                const dr::ChunkBounds b = dr::chunk_bounds(count, k, n);
                REQUIRE(b.begin == next);  // contiguous and in order
                REQUIRE(b.end > b.begin);  // never empty
                for (int i = 0; i < count; ++i)
                    if (i >= b.begin && i < b.end) {
                        owner[size_t(i)] = k;
                        ++owners[size_t(i)];
                    }
                smallest = std::min(smallest, b.end - b.begin);
                largest = std::max(largest, b.end - b.begin);
                next = b.end;
            }
            REQUIRE(next == count);
            REQUIRE(std::all_of(owners.begin(), owners.end(), [](int c) { return c == 1; }));
            REQUIRE(std::is_sorted(owner.begin(), owner.end()));
            REQUIRE(largest - smallest <= 1);
            REQUIRE(smallest == count / n);
        }
    // Huge counts do not overflow the arithmetic.
    const dr::ChunkBounds last = dr::chunk_bounds(2000000000, 999, 1000);
    CHECK(last.begin == 1998000000);
    CHECK(last.end == 2000000000);
}

TEST_CASE("render --chunk K/N renders chunk K (from 0) of the selected frames", "[farm]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", small_sequence(9));
    // Frames 1:7 (7 frames) in 3 chunks: 1:2, 3:4, 5:7.
    CliResult r = run_deformray(d, "render " + sq(seq) + " -q --frames 1:7 --chunk 1/3");
    REQUIRE(r.code == 0);
    CHECK(list_dir(d.path() / "out") == frame_files(3, 4));
    r = run_deformray(d, "render " + sq(seq) + " -q --chunk 2/3");  // all 9 frames: 6:8
    REQUIRE(r.code == 0);
    std::vector<std::string> expected = frame_files(3, 4), last = frame_files(6, 8);
    expected.insert(expected.end(), last.begin(), last.end());
    CHECK(list_dir(d.path() / "out") == expected);
}

TEST_CASE("render: a bad --chunk exits 2 with one line and writes no frames", "[farm]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", small_sequence(6));
    // Each case is a process start (about half a second), so the list is kept short.
    const std::vector<std::pair<std::string, std::string>> cases = {
        {"0/0", "0 <= K < N"}, {"4/4", "0 <= K < N"}, {"0/3", "3 chunks but only 2 frames"},
        {"x", "expected K/N"}, {"1/2/3", "K/N"},      {"99999999999/4", "K/N"},
    };
    for (const auto& [chunk, mention] : cases) {
        INFO("--chunk '" << chunk << "'");
        const std::string frames = chunk == "0/3" ? " --frames 2:3" : "";
        const CliResult r =
            run_deformray(d, "render " + sq(seq) + " -q --chunk " + sq(chunk) + frames);
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains("--chunk") && Catch::Contains(mention));
        CHECK(list_dir(d.path() / "out").empty());
    }
}

TEST_CASE("verify: names missing and cut-short frames and the chunks to resubmit", "[farm]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", small_sequence(8));
    REQUIRE(run_deformray(d, "render " + sq(seq) + " -q").code == 0);
    const std::string verify = "verify " + sq(seq) + " --chunks 4";
    CliResult r = run_deformray(d, verify);
    CHECK(r.code == 0);
    CHECK_THAT(r.out, Catch::Contains("8 complete, 0 missing, 0 incomplete"));
    CHECK_THAT(r.out, !Catch::Contains("resubmit"));

    // Chunk 0 loses frame 1; chunk 3's frame 7 is cut short (a header, no pixels), chunk 1's
    // frame 2 is damaged in place (its size kept, a byte of its pixel data flipped), and chunk
    // 2's frame 4 has the wrong size for --resolution.
    fs::remove(d.path() / "out" / frame_name("f", 1, ".png"));
    const std::string seven = d.file("out/" + frame_name("f", 7, ".png"));
    const std::string bytes = read_text(seven);
    d.write("out/" + frame_name("f", 7, ".png"), bytes.substr(0, bytes.size() / 3));
    std::string two = read_text(d.file("out/" + frame_name("f", 2, ".png")));
    const size_t pixels = two.find("IDAT");
    REQUIRE(pixels != std::string::npos);
    two[pixels + 10] = char(two[pixels + 10] ^ 0x55);
    d.write("out/" + frame_name("f", 2, ".png"), two);
    r = run_deformray(d, verify);
    CHECK(r.code == 5);
    CHECK_THAT(r.out, Catch::Contains("chunk 0 (frames 0:1): 1 missing (1)\n"));
    CHECK_THAT(r.out, Catch::Contains("chunk 1 (frames 2:3): 1 incomplete (2)\n"));
    CHECK_THAT(r.out, Catch::Contains("chunk 3 (frames 6:7): 1 incomplete (7)\n"));
    CHECK_THAT(r.out, Catch::Contains("5 complete, 1 missing, 2 incomplete"));
    CHECK_THAT(r.out, Catch::EndsWith("resubmit: --array=0-1,3\n"));
    // The report is ours alone: libpng, left to decode the cut or damaged frame, would print its
    // own "libpng error: ..." line to stderr.
    CHECK(r.err.empty());

    // Every frame checked against another size: all four chunks, as one Slurm range.
    r = run_deformray(d, verify + " --resolution 16x12");
    CHECK(r.code == 5);
    CHECK_THAT(r.out, Catch::EndsWith("resubmit: --array=0-3\n"));

    // Resuming only the named chunks completes the sequence.
    for (int k : {0, 1, 3})
        REQUIRE(run_deformray(
                    d, "render " + sq(seq) + " -q --resume --chunk " + std::to_string(k) + "/4")
                    .code == 0);
    CHECK(run_deformray(d, verify).code == 0);

    r = run_deformray(d, "verify " + sq(seq) + " --chunks 9");
    CHECK(r.code == 2);
    CHECK(count_lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains("--chunks 9"));
}

TEST_CASE("plan: one row per chunk with the frames --chunk renders, from one measured frame",
          "[farm]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", small_sequence(7));
    const std::string json = d.file("plan.json");
    const CliResult r =
        run_deformray(d, "plan " + sq(seq) + " --chunks 3 --threads 1 --json " + sq(json));
    REQUIRE(r.code == 0);
    CHECK_THAT(r.out, Catch::Contains("frames 0:6 (7)") && Catch::Contains("--mem="));
    // Chunks 0:1, 2:3, 4:6 in the table and the JSON, nothing written to the output pattern.
    const std::string text = read_text(json);
    const std::regex row(
        R"re(\{"chunk": (\d+), "first": (\d+), "last": (\d+), "frames": (\d+), "seconds": ([0-9.]+), "peak_rss_mib": ([0-9.]+)\})re");
    std::vector<std::vector<double>> rows;
    for (auto it = std::sregex_iterator(text.begin(), text.end(), row);
         it != std::sregex_iterator(); ++it) {
        std::vector<double> v;
        for (size_t i = 1; i <= 6; ++i) v.push_back(std::stod((*it)[i].str()));
        rows.push_back(v);
    }
    REQUIRE(rows.size() == 3);
    const int expected[3][2] = {{0, 1}, {2, 3}, {4, 6}};
    for (int k = 0; k < 3; ++k) {
        INFO("chunk " << k);
        CHECK(rows[k][0] == k);
        CHECK(rows[k][1] == expected[k][0]);
        CHECK(rows[k][2] == expected[k][1]);
        CHECK(rows[k][3] == expected[k][1] - expected[k][0] + 1);
        CHECK(rows[k][4] > 0);
        CHECK(rows[k][5] > 1);  // MiB: a process with a scene loaded
    }
    CHECK(rows[2][4] > rows[1][4]);  // a chunk with a frame more takes longer
    CHECK(list_dir(d.path() / "out").empty());
    std::smatch m;
    REQUIRE(std::regex_search(text, m, std::regex(R"re("threads": (\d+))re")));
    CHECK(m[1].str() == "1");

    const CliResult bad = run_deformray(d, "plan " + sq(seq) + " --chunks 8");
    CHECK(bad.code == 2);
    CHECK(count_lines(bad.err) == 1);
    CHECK_THAT(bad.err, Catch::Contains("--chunks 8"));
}

TEST_CASE("render: a finished frame removes the temporaries killed writers left beside it",
          "[farm]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", small_sequence(6));
    // What writers killed mid-write leave (pid 4242), and a look-alike that is not one.
    fs::create_directories(d.path() / "out");
    d.write("out/.f.0003.partial-4242.png", "cut short");
    d.write("out/.f.0004.partial-4242.png", "cut short");
    d.write("out/.f.0003.partial-notapid.png", "someone else's");
    CliResult r = run_deformray(d, "verify " + sq(seq) + " --chunks 2");
    CHECK(r.code == 5);
    CHECK_THAT(r.out, Catch::Contains("0 complete, 6 missing") &&
                          Catch::Contains("2 temporary files of killed writers"));
    r = run_deformray(d, "render " + sq(seq) + " -q --frames 3");
    REQUIRE(r.code == 0);
    CHECK(list_dir(d.path() / "out") ==
          (std::vector<std::string>{".f.0003.partial-notapid.png", ".f.0004.partial-4242.png",
                                    "f.0003.png"}));
}
