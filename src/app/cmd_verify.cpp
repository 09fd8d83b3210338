// `deformray verify`: after a render farm ran a sequence as N chunks, check that every frame
// exists and decodes completely, and name the chunks to render again as a ready Slurm --array.
#include <cstdio>
#include <filesystem>

#include "app/cli_flags.h"
#include "app/commands.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"
#include "io/sequence.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

// Exit status when frames are missing or incomplete: the sequence is not finished.
constexpr int kUnfinishedExit = 5;

struct VerifyArgs {
    std::string sequence, frames;
    SettingsFlags settings;  // -o and --resolution only
    int chunks = 0;
};

struct ChunkReport {
    int id;
    FrameRange range;
    std::vector<int> missing, incomplete;
    bool finished() const { return missing.empty() && incomplete.empty(); }
};

ChunkReport check_chunk(const FramePattern& pattern, const SequenceSettings& s, FrameRange range,
                        int id) {
    ChunkReport r{id, range, {}, {}};
    for (int f = range.first; f <= range.last; ++f) {
        const std::string path = pattern.path(f);
        if (!path_exists(path))
            r.missing.push_back(f);
        else if (!image_complete(path, s.width, s.height))
            r.incomplete.push_back(f);
    }
    return r;
}

void print_chunk(const ChunkReport& r) {
    std::printf("chunk %d (frames %d:%d):", r.id, r.range.first, r.range.last);
    if (!r.missing.empty())
        std::printf(" %zu missing (%s)", r.missing.size(), list_ranges(r.missing, ':').c_str());
    if (!r.incomplete.empty())
        std::printf(" %zu incomplete (%s)", r.incomplete.size(),
                    list_ranges(r.incomplete, ':').c_str());
    std::printf("\n");
}

int run_verify(const VerifyArgs& a) {
    Sequence seq = load_sequence(a.sequence);
    SequenceSettings& s = seq.settings;
    a.settings.apply(s);
    const FrameRange range = parse_frames(a.frames, s);
    check_chunk_count("--chunks " + std::to_string(a.chunks), a.chunks, range);
    const FramePattern pattern(s.pattern);
    std::vector<int> resubmit;
    int missing = 0, incomplete = 0, partials = 0;
    for (int k = 0; k < a.chunks; ++k) {
        const ChunkReport r = check_chunk(pattern, s, chunk_range(range, k, a.chunks), k);
        missing += int(r.missing.size());
        incomplete += int(r.incomplete.size());
        if (!r.finished()) {
            print_chunk(r);
            resubmit.push_back(k);
        }
    }
    for (int f = range.first; f <= range.last; ++f)
        partials += int(partial_files(pattern.path(f)).size());
    std::printf("verify: %d frames in %d chunks: %d complete, %d missing, %d incomplete\n",
                range.count(), a.chunks, range.count() - missing - incomplete, missing, incomplete);
    if (partials > 0)
        std::printf(
            "verify: %d temporary files of killed writers beside the frames (ignored; a "
            "finished frame removes its own)\n",
            partials);
    if (resubmit.empty()) return 0;
    std::printf("resubmit: --array=%s\n", list_ranges(resubmit, '-').c_str());
    return kUnfinishedExit;
}

}  // namespace

Action add_verify(CLI::App& app) {
    auto a = std::make_shared<VerifyArgs>();
    CLI::App* cmd = app.add_subcommand(
        "verify", "check that every frame of a chunked render exists and decodes completely");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("--chunks", a->chunks, "the number of chunks the frames were split into")
        ->required()
        ->check(CLI::Range(1, 1000000));
    cmd->add_option("-o,--output", a->settings.pattern,
                    "output pattern the chunks were rendered to");
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B the chunks split");
    cmd->add_option("--resolution", a->settings.resolution, "image size WxH the frames must have");
    return [a] { return run_verify(*a); };
}

}  // namespace dr::app
