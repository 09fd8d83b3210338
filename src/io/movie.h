#pragma once
// A numbered image sequence encoded as one movie by ffmpeg, run as a child process with an
// argument vector (no shell). The movie is encoded to a hidden temporary file beside the target
// and renamed into place, so a failed or interrupted encode leaves no movie, and an existing movie
// is replaced only when asked.
#include <functional>
#include <string>

namespace dr {

// .mp4: H.264, 4:2:0 (odd frame sizes padded by one pixel); .webm: VP9, 4:2:0; .gif: a palette
// computed from all frames.
enum class MovieFormat { mp4, webm, gif };

// The format a movie path asks for, by its extension; InputError naming the path otherwise.
MovieFormat movie_format(const std::string& path);

// The quality (crf) each format uses unless told; gif has none (-1).
int default_crf(MovieFormat format);

struct MovieSpec {
    std::string path;            // the movie file
    std::string frames_pattern;  // the frames' pattern, as FramePattern spells it
    int first = 0, count = 1;    // the frames first .. first + count - 1
    double fps = 24;             // the sequence's frame rate
    int crf = -1;                // -1: default_crf
    bool overwrite = false;      // replace an existing movie
};

// The ffmpeg to run: $DEFORMRAY_FFMPEG when it is set, else the first `ffmpeg` on PATH. When
// there is none, an InputError that says how to install it.
std::string find_ffmpeg();

// What can be checked before a frame exists, so that a long render does not end in a failure:
// the format and quality, ffmpeg (found, running and with the format's encoder), the target (an
// existing movie is an error unless spec.overwrite) and its directory (created, writable).
// Returns the ffmpeg to run; throws InputError.
std::string check_movie(const MovieSpec& spec);

struct MovieResult {
    bool stopped = false;                   // stop_requested ended the encode; no movie was written
    int frame_width = 0, frame_height = 0;  // the frames' size
    int width = 0, height = 0;              // the movie's: one pixel more on an odd side for H.264
    bool padded() const { return width != frame_width || height != frame_height; }
};

// Encodes the frames, which must all exist, into spec.path. ffmpeg's output is captured; a
// failure is an OutputError ending with ffmpeg's last error line. stop_requested is asked while
// ffmpeg runs; true kills it. Either way, no temporary file and no partial movie remain.
MovieResult encode_movie(const MovieSpec& spec, const std::string& ffmpeg,
                         const std::function<bool()>& stop_requested);

}  // namespace dr
