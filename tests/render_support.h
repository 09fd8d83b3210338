#pragma once
// Helpers for the renderer's tests: running the CLI, reading frames back with OpenImageIO,
// listing output directories, file times, and small sequence files.
#include <OpenImageIO/imageio.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "test_support.h"

namespace drtest {

namespace fs = std::filesystem;

struct CliResult {
    int code = -1;
    std::string out, err;
};

inline std::string sq(const std::string& s) {
    std::string r = "'";
    for (char c : s) r += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return r + "'";
}

// Runs `deformray ARGS` (ARGS already quoted where needed) in `cwd` (default: the current
// directory), with stdout and stderr captured into files under `logs`. `shell` runs first in the
// same shell (limits, traps) and so applies to deformray.
inline CliResult run_deformray(const TempDir& logs, const std::string& args,
                               const std::string& cwd = "", const std::string& shell = "") {
    static int counter = 0;
    const std::string tag = std::to_string(counter++);
    const std::string out = logs.file(".cli-out" + tag), err = logs.file(".cli-err" + tag);
    std::string cmd = shell.empty() ? "" : shell + "; ";
    if (!cwd.empty()) cmd += "cd " + sq(cwd) + " && ";
    cmd += sq(DEFORMRAY_BIN) + " " + args + " >" + sq(out) + " 2>" + sq(err);
    const int status = std::system(cmd.c_str());
    CliResult r;
    r.code = (status != -1 && WIFEXITED(status)) ? WEXITSTATUS(status) : -1;
    r.out = read_text(out);
    r.err = read_text(err);
    std::error_code ec;
    fs::remove(out, ec);
    fs::remove(err, ec);
    return r;
}

inline int count_lines(const std::string& s) {
    return int(std::count(s.begin(), s.end(), '\n')) + (!s.empty() && s.back() != '\n' ? 1 : 0);
}

struct Pixels {
    bool ok = false;
    int width = 0, height = 0, channels = 0;
    std::vector<float> data;
};

// Decodes an image file to floats (what the file holds, converted by OpenImageIO).
inline Pixels read_pixels(const std::string& path) {
    Pixels p;
    auto in = OIIO::ImageInput::open(path);
    if (!in) return p;
    const OIIO::ImageSpec& spec = in->spec();
    p.width = spec.width;
    p.height = spec.height;
    p.channels = spec.nchannels;
    p.data.resize(size_t(p.width) * p.height * p.channels);
    p.ok = in->read_image(0, 0, 0, p.channels, OIIO::TypeDesc::FLOAT, p.data.data());
    in->close();
    return p;
}

// True when both decode, have the same shape and the same float bits everywhere.
inline bool same_pixels(const Pixels& a, const Pixels& b) {
    return a.ok && b.ok && a.width == b.width && a.height == b.height && a.channels == b.channels &&
           std::memcmp(a.data.data(), b.data.data(), a.data.size() * sizeof(float)) == 0;
}

// Every entry's file name in `dir`, sorted (hidden files included).
inline std::vector<std::string> list_dir(const fs::path& dir) {
    std::vector<std::string> names;
    std::error_code ec;
    if (!fs::exists(dir, ec)) return names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
}

// A fixed old modification time: a file that still has it afterwards was not rewritten.
inline fs::file_time_type old_time() {
    return fs::file_time_type::clock::now() - std::chrono::hours(24 * 365 * 5);
}

inline std::string frame_name(const std::string& stem, int frame, const std::string& ext) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%04d", frame);
    return stem + "." + buf + ext;
}

// An animated sequence: two instances of one icosphere under a wave and a twist, a torus and a
// ground box, a sun and a point light. `output` is pasted as the [output] table's body.
inline std::string animated_sequence(const std::string& output, int frames = 6,
                                     const std::string& policy = "volume:1.5+every:20") {
    return "frames = { count = " + std::to_string(frames) +
           ", fps = 12 }\n"
           "camera = { fov = 45, from = [0.3, 1.6, 3.2], at = [0, 0.4, 0] }\n"
           "bvh = { builder = \"sah\", leaf_size = 2, policy = \"" +
           policy +
           "\" }\n"
           "render = { ambient = 0.12 }\n"
           "[output]\n" +
           output +
           "\n"
           "[[lights]]\n"
           "type = \"direct\"\n"
           "direction = [1, 2, 0.5]\n"
           "color = [1, 0.95, 0.9]\n"
           "[[lights]]\n"
           "type = \"point\"\n"
           "position = [-1, 2.5, 1.5]\n"
           "intensity = 4\n"
           "[[meshes]]\n"
           "name = \"blob\"\n"
           "icosphere = { level = 2, radius = 0.45 }\n"
           "color = [0.8, 0.5, 0.3]\n"
           "deform = [{ type = \"wave\", amplitude = 0.12, wavelength = 0.4, speed = 1.5 },\n"
           "          { type = \"twist\", rate = 2.5, frequency = 1 }]\n"
           "[[instances]]\n"
           "mesh = \"blob\"\n"
           "translate = [-0.6, 0.5, 0]\n"
           "[[instances]]\n"
           "mesh = \"blob\"\n"
           "translate = [0.6, 0.55, -0.1]\n"
           "rotate = { y = 0.7, x = 0.3 }\n"
           "[[meshes]]\n"
           "name = \"ring\"\n"
           "torus = { major = 0.35, minor = 0.1, nu = 16, nv = 8 }\n"
           "deform = [{ type = \"twist\", rate = 3, frequency = 2, axis = \"x\" }]\n"
           "[[instances]]\n"
           "mesh = \"ring\"\n"
           "translate = [0, 1.1, -0.3]\n"
           "rotate = { x = 1.2 }\n"
           "[[meshes]]\n"
           "name = \"ground\"\n"
           "box = [5, 0.1, 5]\n"
           "color = [0.6, 0.6, 0.65]\n";
}

}  // namespace drtest
