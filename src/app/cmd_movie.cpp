// `deformray movie`: the frames of a sequence already on disk, encoded as one movie by ffmpeg
// (io/movie.h). `render --movie` encodes through the same function once its frames are written.
#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "app/cli_flags.h"
#include "app/commands.h"
#include "app/interrupt.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"
#include "io/sequence.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

// Exit status when frames are missing or incomplete, as `verify` gives.
constexpr int kUnfinishedExit = 5;

// Frames named in full in the refusal; the rest are counted.
constexpr size_t kNamedFrames = 3;

struct MovieArgs {
    std::string sequence, output, frames;
    SettingsFlags settings;  // --input (the frames' pattern) and --resolution only
    int crf = -1;
    bool overwrite = false, quiet = false;
};

const char* codec_name(MovieFormat f) {
    switch (f) {
        case MovieFormat::mp4:
            return "H.264";
        case MovieFormat::webm:
            return "VP9";
        case MovieFormat::gif:
            return "gif";
    }
    return "";
}

// Without -o: beside the frames, named after the sequence file.
std::string default_movie_path(const std::string& sequence, const FramePattern& pattern,
                               int first) {
    const fs::path dir = fs::path(pattern.path(first)).parent_path();
    return (dir / (fs::path(sequence).stem().string() + ".mp4")).string();
}

// One line naming what is not there, or "" when every frame is complete.
std::string unfinished_frames(const FramePattern& pattern, FrameRange range,
                              const SequenceSettings& s) {
    std::vector<int> missing, incomplete;
    for (int f = range.first; f <= range.last; ++f) {
        const std::string path = pattern.path(f);
        if (!path_exists(path))
            missing.push_back(f);
        else if (!image_complete(path, s.width, s.height))
            incomplete.push_back(f);
    }
    if (missing.empty() && incomplete.empty()) return "";
    std::string line = "movie: " + std::to_string(missing.size() + incomplete.size()) + " of " +
                       std::to_string(range.count()) + " frames are not finished:";
    if (!missing.empty()) {
        line += " missing " + list_ranges(missing, ':') + " (";
        for (size_t i = 0; i < missing.size() && i < kNamedFrames; ++i)
            line += (i ? ", " : "") + pattern.path(missing[i]);
        if (missing.size() > kNamedFrames)
            line += " and " + std::to_string(missing.size() - kNamedFrames) + " more";
        line += ")";
    }
    if (!incomplete.empty())
        line += std::string(missing.empty() ? "" : ";") + " incomplete or not " +
                std::to_string(s.width) + "x" + std::to_string(s.height) + " " +
                list_ranges(incomplete, ':');
    return line + "; render them first, e.g. with render --resume";
}

int run_movie(const MovieArgs& a) {
    catch_interrupts();
    Sequence seq = load_sequence(a.sequence);
    SequenceSettings& s = seq.settings;
    a.settings.apply(s);
    const FrameRange range = parse_frames(a.frames, s);
    const FramePattern pattern(s.pattern);
    // Frames rendered at a --resolution of their own need not be told it again: the first frame
    // sets the size every frame must have.
    if (a.settings.resolution.empty() && path_exists(pattern.path(range.first))) {
        const ImageSize size = image_size(pattern.path(range.first));
        s.width = size.width;
        s.height = size.height;
    }
    if (!pattern.has_frame_field() && range.last > range.first)
        throw InputError("frames pattern '" + s.pattern +
                         "' has no frame field (#### or %04d) but " +
                         std::to_string(range.count()) + " frames are to be encoded");
    MovieSpec spec;
    spec.path = a.output.empty() ? default_movie_path(a.sequence, pattern, range.first) : a.output;
    spec.frames_pattern = s.pattern;
    spec.first = range.first;
    spec.count = range.count();
    spec.fps = s.fps;
    spec.crf = a.crf;
    spec.overwrite = a.overwrite;
    const std::string ffmpeg = check_movie(spec);
    const std::string unfinished = unfinished_frames(pattern, range, s);
    if (!unfinished.empty()) {
        std::fprintf(stderr, "deformray: %s\n", terminal_safe(unfinished).c_str());
        return kUnfinishedExit;
    }
    return encode_frames(spec, ffmpeg, a.quiet);
}

}  // namespace

int encode_frames(const MovieSpec& spec, const std::string& ffmpeg, bool quiet) {
    // ffmpeg runs silent; a long encode still says what is going on.
    if (!quiet && ::isatty(STDERR_FILENO))
        std::fprintf(stderr, "movie: encoding %d frames to %s\n", spec.count,
                     terminal_safe(spec.path).c_str());
    const MovieResult r = encode_movie(spec, ffmpeg, [] { return interrupt_signal() != 0; });
    if (r.stopped) {
        std::fprintf(stderr,
                     "deformray: interrupted (signal %d) while encoding %s; no movie "
                     "was written\n",
                     interrupt_signal(), terminal_safe(spec.path).c_str());
        return exit_status_for_signal(interrupt_signal());
    }
    if (quiet) return 0;
    const MovieFormat format = movie_format(spec.path);
    std::fprintf(stderr, "movie: %s: %d frame%s at %g fps, %dx%d, %s",
                 terminal_safe(spec.path).c_str(), spec.count, spec.count == 1 ? "" : "s", spec.fps,
                 r.width, r.height, codec_name(format));
    if (format != MovieFormat::gif)
        std::fprintf(stderr, " crf %d", spec.crf >= 0 ? spec.crf : default_crf(format));
    if (r.padded())
        std::fprintf(stderr,
                     " (the frames are %dx%d: H.264 4:2:0 needs even sizes, so the last %s "
                     "repeated once)",
                     r.frame_width, r.frame_height,
                     r.width != r.frame_width && r.height != r.frame_height ? "column and row are"
                     : r.width != r.frame_width                             ? "column is"
                                                                            : "row is");
    std::fprintf(stderr, "\n");
    return 0;
}

Action add_movie(CLI::App& app) {
    auto a = std::make_shared<MovieArgs>();
    CLI::App* cmd = app.add_subcommand(
        "movie",
        "encode a sequence's rendered frames as a movie (.mp4, .webm or .gif) with ffmpeg");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("-o,--output", a->output,
                    "the movie: .mp4 (H.264), .webm (VP9) or .gif (default: <frames' "
                    "directory>/<sequence name>.mp4)");
    cmd->add_option("-i,--input", a->settings.pattern,
                    "the frames' pattern, as render's -o took it (default: the sequence's)");
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B (default: all)");
    cmd->add_option("--resolution", a->settings.resolution,
                    "image size WxH the frames must have (default: the first frame's)");
    cmd->add_option("--crf", a->crf,
                    "quality, lower is better: .mp4 0-51 (default 18), .webm 0-63 (default 31)");
    cmd->add_flag("--overwrite", a->overwrite, "replace an existing movie");
    cmd->add_flag("-q,--quiet", a->quiet, "no summary");
    return [a] { return run_movie(*a); };
}

}  // namespace dr::app
