#pragma once
// The flags several commands share, and their parsing: the frame range and chunk flags, the flags
// that override a sequence file's settings, and the tree builder's flags. A bad value is an
// InputError naming the flag.
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "bvh/build.h"
#include "io/sequence.h"

namespace dr::app {

struct FrameRange {
    int first, last;
    int count() const { return last - first + 1; }
};

// "A:B" (inclusive) or "A", checked against the sequence's frames; empty means all of them.
FrameRange parse_frames(const std::string& text, const SequenceSettings& s);

// Throws InputError naming `flag` unless `range` splits into n non-empty chunks.
void check_chunk_count(const std::string& flag, int n, FrameRange range);
// "K/N": the K-th of N contiguous chunks of `range` (K counts from 0, like Slurm array task ids),
// chunk sizes differing by at most one frame. Throws InputError unless 0 <= K < N <= frames.
FrameRange parse_chunk(const std::string& text, FrameRange range);
// Chunk k of n of `range` (0 <= k < n <= range.count()).
FrameRange chunk_range(FrameRange range, int k, int n);
// Sorted numbers as runs, e.g. {1,2,3,7} gives "1<sep>3,7" (Slurm's --array wants sep '-').
std::string list_ranges(const std::vector<int>& sorted, char sep);

// "WxH" into the settings; empty leaves them.
void apply_resolution(const std::string& text, SequenceSettings& s);

// The flags that override a sequence file's settings, shared by the commands that render it.
struct SettingsFlags {
    std::string pattern, policy, resolution;  // -o, --policy, --resolution WxH
    int samples = 0;                          // --samples; 0 keeps the file's
    std::string shutter;                      // --shutter OPEN,CLOSE; empty keeps the file's
    int motion_steps = 0;                     // --motion-steps; 0 keeps the file's
    void apply(SequenceSettings& s) const;    // throws InputError for a bad --resolution
    // --shutter and --motion-steps into the sequence's shutter; throws InputError naming the flag.
    void apply_shutter(Sequence& seq) const;
};

// --builder, --leaf-size and --bins, shared by every command that builds a tree.
struct TreeFlags {
    std::string builder = to_string(BuildOptions{}.strategy);
    BuildOptions options;
    void add_to(CLI::App& cmd);
    BuildOptions resolve() const;  // throws InputError naming the flag
};

}  // namespace dr::app
