// `deformray render` from outside: images that do not depend on policy, thread count, SIMD
// instruction set or frame range; exit status 2 with one line for bad sequences and flags, writing
// nothing; atomic frame writes, --overwrite, --resume; the stats files; where relative paths lead.
#include <catch2/catch.hpp>
#include <map>
#include <regex>
#include <set>

#include "io/image_io.h"

#include "render_support.h"

using namespace drtest;

namespace {

constexpr int kW = 64, kH = 48;

std::string output_table(const std::string& pattern, int samples = 4) {
    return "pattern = \"" + pattern + "\"\nwidth = " + std::to_string(kW) +
           "\nheight = " + std::to_string(kH) + "\nsamples = " + std::to_string(samples);
}

std::vector<std::string> frame_names(const std::string& stem, int first, int last,
                                     const std::string& ext) {
    std::vector<std::string> v;
    for (int f = first; f <= last; ++f) v.push_back(frame_name(stem, f, ext));
    return v;
}

CliResult render(const TempDir& d, const std::string& seq, const std::string& flags) {
    return run_deformray(d, "render " + sq(seq) + " " + flags);
}

std::map<std::string, std::string> read_all(const fs::path& dir) {
    std::map<std::string, std::string> m;
    for (const std::string& n : list_dir(dir)) m[n] = read_text((dir / n).string());
    return m;
}

std::map<std::string, fs::file_time_type> times_of(const fs::path& dir) {
    std::map<std::string, fs::file_time_type> m;
    for (const std::string& n : list_dir(dir)) m[n] = fs::last_write_time(dir / n);
    return m;
}

void age_all(const fs::path& dir, fs::file_time_type t) {
    for (const std::string& n : list_dir(dir)) fs::last_write_time(dir / n, t);
}

std::vector<std::string> split(const std::string& s, char sep) {
    std::vector<std::string> out;
    size_t start = 0;
    for (;;) {
        const size_t p = s.find(sep, start);
        out.push_back(s.substr(start, p == std::string::npos ? p : p - start));
        if (p == std::string::npos) return out;
        start = p + 1;
    }
}

}  // namespace

TEST_CASE("render: images do not depend on policy, thread count, instruction set or frame range",
          "[render_cli]") {
    TempDir d;
    const std::string seq =
        d.write("anim.toml", animated_sequence(output_table("unused/f.####.exr"), 6, "refit"));
    struct Variant {
        std::string name, flags;
        int first = 0, last = 5;
    };
    // Each variant is a separate process (about half a second of start-up each), so the list is
    // kept to what the contract names.
    const std::vector<Variant> variants = {
        {"refit", "--policy refit --threads 2"},
        {"rebuild", "--policy rebuild --threads 2"},
        {"every2", "--policy every:2"},
        {"volume101", "--policy volume:1.01"},
        {"refit-t1", "--policy refit --threads 1"},
        // The default is the best the CPU runs (AVX2 on most machines): the baseline must agree.
        {"sse2", "--policy refit --simd sse2"},
        {"alone", "--policy refit --frames 3:3", 3, 3},
    };
    std::map<std::string, std::string> stats;
    for (const Variant& v : variants) {
        INFO(v.name);
        const std::string pattern = d.file(v.name + "/f.####.exr");
        const std::string csv = d.file(v.name + ".csv");
        const CliResult r =
            render(d, seq, "-q -o " + sq(pattern) + " --stats " + sq(csv) + " " + v.flags);
        REQUIRE(r.code == 0);
        CHECK(r.err.empty());
        CHECK(list_dir(d.path() / v.name) == frame_names("f", v.first, v.last, ".exr"));
        stats[v.name] = read_text(csv);
    }
    // The variants really drove the trees differently.
    auto build_frames = [&](const std::string& name) {
        std::vector<int> b;
        const auto lines = split(stats[name], '\n');
        for (size_t i = 1; i < lines.size(); ++i) {
            const auto f = split(lines[i], ',');
            if (f.size() > 1 && f[1] == "build") b.push_back(std::stoi(f[0]));
        }
        return b;
    };
    CHECK(build_frames("refit") == std::vector<int>{0});
    CHECK(build_frames("rebuild") == (std::vector<int>{0, 1, 2, 3, 4, 5}));
    CHECK(build_frames("every2") == (std::vector<int>{0, 2, 4}));
    CHECK(build_frames("alone") == std::vector<int>{3});
    CHECK(build_frames("volume101").size() > 1);

    // Every variant's frames equal the refit run's, float for float.
    std::vector<Pixels> reference;
    for (int f = 0; f <= 5; ++f) {
        reference.push_back(read_pixels(d.file("refit/" + frame_name("f", f, ".exr"))));
        REQUIRE(reference.back().ok);
        CHECK(reference.back().width == kW);
        CHECK(reference.back().height == kH);
        CHECK(reference.back().channels == 3);
    }
    for (const Variant& v : variants)
        for (int f = v.first; f <= v.last; ++f) {
            INFO(v.name << " frame " << f);
            CHECK(same_pixels(read_pixels(d.file(v.name + "/" + frame_name("f", f, ".exr"))),
                              reference[size_t(f)]));
        }
    // The animation moves: consecutive frames differ, so the comparison above means something.
    for (int f = 0; f < 5; ++f) {
        INFO("frames " << f << " and " << f + 1);
        CHECK_FALSE(same_pixels(reference[size_t(f)], reference[size_t(f) + 1]));
    }
}

namespace {

struct BadSequence {
    const char* what;
    std::string text;
    int line;
    std::string key;
};

}  // namespace

TEST_CASE("render: bad input exits 2 with one line and writes no frames", "[render_cli]") {
    SECTION(
        "a bad sequence file exits 2 with one line naming file:line:column and the key, "
        "and writes no frames") {
        const std::string mesh = "[[meshes]]\nname = \"a\"\nbox = [1, 1, 1]\n";
        const std::string head =
            "frames = { count = 3 }\n[output]\npattern = \"out/f.####.png\"\n"
            "width = 16\nheight = 12\n";  // lines 1-5
        const std::vector<BadSequence> cases = {
            {"unknown top-level key", "bogus = 1\n" + head + mesh, 1, "bogus"},
            {"unknown nested key", head + "[camera]\nfvo = 30\n" + mesh, 7, "camera.fvo"},
            {"wrong type",
             "frames = { count = 3 }\n[output]\npattern = \"out/f.####.png\"\nwidth = \"big\"\n" +
                 mesh,
             4, "output.width"},
            {"out of range", "[frames]\ncount = 0\n[output]\npattern = \"out/f.####.png\"\n" + mesh,
             2, "frames.count"},
            {"missing mesh file", head + "[[meshes]]\nname = \"a\"\nfile = \"gone.obj\"\n", 8,
             "meshes[0].file"},
            {"unknown mesh in an instance", head + mesh + "[[instances]]\nmesh = \"ghost\"\n", 10,
             "instances[0].mesh"},
            {"duplicate mesh name", head + mesh + "[[meshes]]\nname = \"a\"\nicosphere = {}\n", 10,
             "meshes[1].name"},
            {"syntax error", head + mesh + "[[instances]\nmesh = \"a\"\n", 9, ""},
        };
        TempDir d;
        for (const BadSequence& c : cases) {
            INFO(c.what << ":\n" << c.text);
            const std::string seq = d.write("bad.toml", c.text);
            const CliResult r = render(d, seq, "-q");
            CHECK(r.code == 2);
            CHECK(count_lines(r.err) == 1);
            CHECK_THAT(r.err, Catch::Contains(seq + ":" + std::to_string(c.line) + ":"));
            CHECK_THAT(r.err, Catch::Contains(c.key));
            CHECK(list_dir(d.path() / "out").empty());
        }
    }
    SECTION("a pattern without a frame field is an error for more than one frame") {
        TempDir d;
        const std::string mesh = "[[meshes]]\nname = \"a\"\nbox = [1, 1, 1]\n";
        const std::string seq = d.write("s.toml",
                                        "frames = { count = 3 }\noutput = { pattern = "
                                        "\"out/still.png\", width = 16, height = 12 }\n" +
                                            mesh);
        CliResult r = render(d, seq, "-q");
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains("still.png") && Catch::Contains("frame field"));
        CHECK(list_dir(d.path() / "out").empty());
        r = render(d, seq, "-q --frames 0:1 -o " + sq(d.file("out/other.png")));
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains("other.png"));
        CHECK(list_dir(d.path() / "out").empty());
        // One frame needs no field.
        r = render(d, seq, "-q --frames 1:1");
        CHECK(r.code == 0);
        CHECK(list_dir(d.path() / "out") == std::vector<std::string>{"still.png"});
        const Pixels p = read_pixels(d.file("out/still.png"));
        CHECK(p.ok);
        CHECK(p.width == 16);
        CHECK(p.height == 12);
    }
    SECTION("bad flags exit 2 with one line and write no frames") {
        TempDir d;
        const std::string seq =
            d.write("anim.toml", animated_sequence(output_table("out/f.####.png", 1), 6));
        const std::vector<std::pair<std::string, std::string>> cases = {
            {"--frames 4:9", "4:9"},
            {"--policy volume:abc", "volume:abc"},
            {"--simd neon", "--simd"},
            {"-o " + sq(d.file("out/f.####.xyz")), ".xyz"},
        };
        for (const auto& [flags, mention] : cases) {
            INFO(flags);
            const CliResult r = render(d, seq, "-q " + flags);
            CHECK(r.code == 2);
            CHECK(count_lines(r.err) == 1);
            CHECK_THAT(r.err, Catch::Contains(mention));
            CHECK(list_dir(d.path() / "out").empty());
        }
        const CliResult r = run_deformray(d, "render " + sq(d.file("missing.toml")) + " -q");
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains("missing.toml"));
    }
}

TEST_CASE("render: frames are written atomically and existing frames are never clobbered",
          "[render_cli]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(output_table("out/f.####.png")));
    const fs::path out = d.path() / "out";
    CliResult r = render(d, seq, "-q");
    REQUIRE(r.code == 0);
    // Exactly the frames: no temporary files or probes left beside them or the sequence.
    CHECK(list_dir(out) == frame_names("f", 0, 5, ".png"));
    CHECK(list_dir(d.path()) == (std::vector<std::string>{"anim.toml", "out"}));
    auto original = read_all(out);

    // Again without --overwrite or --resume, with one frame missing: exit 2 before anything is
    // written; the missing frame stays missing, the others keep their bytes and times.
    const auto t_old = old_time();
    age_all(out, t_old);
    fs::remove(out / "f.0004.png");
    r = render(d, seq, "-q");
    CHECK(r.code == 2);
    CHECK(count_lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains("f.0000.png") && Catch::Contains("--overwrite") &&
                          Catch::Contains("--resume"));
    CHECK_FALSE(fs::exists(out / "f.0004.png"));
    auto kept = original;
    kept.erase("f.0004.png");
    CHECK(read_all(out) == kept);
    for (const auto& [name, t] : times_of(out)) {
        INFO(name);
        CHECK(t == t_old);
    }

    // --overwrite replaces every frame: with 1 sample instead of 4 they become what a fresh
    // 1-sample render writes.
    r = render(d, seq, "-q --overwrite --samples 1");
    REQUIRE(r.code == 0);
    r = render(d, seq, "-q --samples 1 -o " + sq(d.file("fresh/f.####.png")));
    REQUIRE(r.code == 0);
    const auto replaced = read_all(out);
    CHECK(list_dir(out) == frame_names("f", 0, 5, ".png"));
    CHECK(replaced == read_all(d.path() / "fresh"));
    for (const auto& [name, bytes] : replaced) {
        INFO(name);
        CHECK(bytes != original.at(name));
        CHECK(fs::last_write_time(out / name) != t_old);
    }
}

TEST_CASE("render --resume renders only missing or incomplete frames, identically",
          "[render_cli]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(output_table("out/f.####.png")));
    const fs::path out = d.path() / "out";
    REQUIRE(render(d, seq, "-q").code == 0);
    const auto original = read_all(out);
    REQUIRE(original.size() == 6);
    const auto t_old = old_time();
    auto check_redone = [&](std::set<std::string> redone) {
        CHECK(read_all(out) == original);
        for (const auto& [name, t] : times_of(out)) {
            INFO(name);
            CHECK((t == t_old) == (redone.count(name) == 0));
        }
    };

    // One deleted frame.
    age_all(out, t_old);
    fs::remove(out / "f.0002.png");
    CliResult r = render(d, seq, "--resume");
    REQUIRE(r.code == 0);
    CHECK_THAT(r.err, Catch::Contains("5 frames already complete"));
    check_redone({"f.0002.png"});

    // Empty, garbage, wrong-size and truncated frames are rendered again. A frame cut short (a
    // copy interrupted, a full disk) keeps a valid header of the right size: not enough.
    {
        std::ofstream(out / "f.0001.png", std::ios::trunc);
        std::ofstream(out / "f.0003.png", std::ios::trunc) << "not a png at all";
        dr::Image small;
        small.width = kW / 2;
        small.height = kH / 2;
        small.rgb.assign(size_t(small.width) * small.height * 3, 0.5f);
        dr::write_image(small, (out / "f.0004.png").string());
        REQUIRE(read_pixels((out / "f.0004.png").string()).width == kW / 2);
        const std::string full = original.at("f.0005.png");
        std::ofstream cut(out / "f.0005.png", std::ios::binary | std::ios::trunc);
        cut << full.substr(0, full.size() / 2);
    }
    age_all(out, t_old);
    r = render(d, seq, "-q --resume");
    REQUIRE(r.code == 0);
    check_redone({"f.0001.png", "f.0003.png", "f.0004.png", "f.0005.png"});
    // Judging a frame is no error: libpng's own "libpng error: ..." line about the cut frame
    // must not reach the user.
    CHECK_THAT(r.err, !Catch::Contains("libpng"));

    // Nothing to do.
    age_all(out, t_old);
    r = render(d, seq, "-q --resume");
    REQUIRE(r.code == 0);
    check_redone({});
    CHECK(list_dir(out) == frame_names("f", 0, 5, ".png"));
}

TEST_CASE("render --stats writes one row per frame, CSV or JSON", "[render_cli]") {
    TempDir d;
    const int samples = 2, lights = 2;
    const std::string seq = d.write(
        "anim.toml", animated_sequence(output_table("out/f.####.png", samples), 7, "refit"));
    // The columns of FrameStats (src/io/stats.h), in this order; others may come between them.
    const std::vector<std::string> documented = {
        "frame",     "action",     "rebuilds",          "refits",
        "deform_ms", "build_ms",   "refit_ms",          "render_ms",
        "rays",      "rays_per_s", "box_tests_per_ray", "tri_tests_per_ray",
        "sah_cost",  "volume",     "sah_ratio",         "volume_ratio"};
    auto has_documented = [&](const std::vector<std::string>& cols) {
        size_t i = 0;
        for (const std::string& c : cols)
            if (i < documented.size() && c == documented[i]) ++i;
        return i == documented.size();
    };
    const uint64_t primary = uint64_t(kW) * kH * samples;
    // Three meshes (two animated) and the top tree: frame 0 builds four trees; later frames
    // touch the two animated meshes and the top tree.
    auto check_row = [&](const std::map<std::string, std::string>& row, int frame) {
        INFO("frame " << frame);
        CHECK(std::stoi(row.at("frame")) == frame);
        const bool build = frame % 3 == 0;
        CHECK(row.at("action") == (build ? "build" : "refit"));
        CHECK(std::stoi(row.at("rebuilds")) == (frame == 0 ? 4 : build ? 3 : 0));
        CHECK(std::stoi(row.at("refits")) == (build ? 0 : 3));
        const uint64_t rays = std::stoull(row.at("rays"));
        CHECK(rays >= primary);
        CHECK(rays <= primary * (1 + lights));
        for (const char* k : {"deform_ms", "build_ms", "refit_ms", "render_ms", "rays_per_s",
                              "box_tests_per_ray", "tri_tests_per_ray", "sah_cost", "volume"})
            CHECK(std::stod(row.at(k)) >= 0);
        CHECK(std::stod(row.at("box_tests_per_ray")) > 0);
        CHECK(std::stod(row.at("sah_cost")) > 0);
        if (build) {
            CHECK(std::stod(row.at("sah_ratio")) == 1);
            CHECK(std::stod(row.at("volume_ratio")) == 1);
        }
    };

    CliResult r = render(d, seq, "-q --policy every:3 --stats " + sq(d.file("s.csv")));
    REQUIRE(r.code == 0);
    const auto lines = split(read_text(d.file("s.csv")), '\n');
    REQUIRE(lines.size() == 9);  // header, 7 rows, and the empty string after the last newline
    CHECK(lines.back().empty());
    const auto header = split(lines[0], ',');
    CHECK(has_documented(header));
    for (int f = 0; f < 7; ++f) {
        const auto fields = split(lines[size_t(f) + 1], ',');
        REQUIRE(fields.size() == header.size());
        std::map<std::string, std::string> row;
        for (size_t i = 0; i < header.size(); ++i) row[header[i]] = fields[i];
        check_row(row, f);
    }

    r = render(d, seq, "-q --overwrite --policy every:3 --stats " + sq(d.file("s.json")));
    REQUIRE(r.code == 0);
    const std::string json = read_text(d.file("s.json"));
    CHECK_THAT(json, Catch::StartsWith("[") && Catch::EndsWith("]\n"));
    const std::regex object(R"(\{([^{}]*)\})");
    const std::regex field(R"re("([a-z_]+)": ("([a-z]*)"|[-+0-9.eE]+))re");
    int f = 0;
    for (auto it = std::sregex_iterator(json.begin(), json.end(), object);
         it != std::sregex_iterator(); ++it, ++f) {
        const std::string body = (*it)[1];
        std::map<std::string, std::string> row;
        std::vector<std::string> keys;
        for (auto jt = std::sregex_iterator(body.begin(), body.end(), field);
             jt != std::sregex_iterator(); ++jt) {
            keys.push_back((*jt)[1]);
            row[(*jt)[1]] = (*jt)[3].matched ? (*jt)[3].str() : (*jt)[2].str();
        }
        CHECK(keys == header);  // the same columns as the CSV, in the same order
        CHECK(has_documented(keys));
        if (has_documented(keys)) check_row(row, f);
    }
    CHECK(f == 7);
}

TEST_CASE("render: sequence paths are relative to the sequence file, -o to the working directory",
          "[render_cli]") {
    TempDir d;
    fs::create_directories(d.path() / "scenes" / "meshes");
    fs::create_directories(d.path() / "work");
    d.write("scenes/meshes/tri.off", "OFF\n3 1 0\n-1 0 -1\n1 0 -1\n0 0 1\n3 0 1 2\n");
    d.write("scenes/s.toml",
            "frames = { count = 2 }\n"
            "output = { pattern = \"renders/f.####.png\", width = 16, height = 12 }\n"
            "camera = { from = [0, 3, 0.1], at = [0, 0, 0] }\n"
            "[[lights]]\n"
            "[[meshes]]\nname = \"t\"\nfile = \"meshes/tri.off\"\n");
    const std::string work = (d.path() / "work").string();
    CliResult r = run_deformray(d, "render ../scenes/s.toml -q", work);
    REQUIRE(r.code == 0);
    CHECK(list_dir(d.path() / "scenes" / "renders") == frame_names("f", 0, 1, ".png"));
    CHECK(list_dir(d.path() / "work").empty());
    r = run_deformray(d, "render ../scenes/s.toml -q -o rel/g.####.png", work);
    REQUIRE(r.code == 0);
    CHECK(list_dir(d.path() / "work" / "rel") == frame_names("g", 0, 1, ".png"));
    CHECK(list_dir(d.path() / "scenes" / "rel").empty());
    // The two runs rendered the same frames.
    for (int f = 0; f <= 1; ++f)
        CHECK(read_text(d.file("scenes/renders/" + frame_name("f", f, ".png"))) ==
              read_text(d.file("work/rel/" + frame_name("g", f, ".png"))));
    // The triangle is in view: the frame is not all background.
    const Pixels p = read_pixels(d.file("scenes/renders/f.0000.png"));
    REQUIRE(p.ok);
    const size_t centre = (size_t(p.height / 2) * p.width + p.width / 2) * p.channels;
    const size_t corner = 0;
    CHECK(p.data[centre] != p.data[corner]);
}

TEST_CASE("render: a frame field in a directory name writes every frame or none", "[render_cli]") {
    // A frame field in a directory name: every frame's directory must be made (and checked)
    // before rendering, not only the first one's, or the run would stop part-way.
    TempDir d;
    const std::string seq =
        d.write("anim.toml", animated_sequence(output_table("dirs/f####/img.png", 1), 3));
    const CliResult r = render(d, seq, "-q");
    const std::vector<std::string> dirs = list_dir(d.path() / "dirs");
    INFO("exit " << r.code << ": " << r.err);
    std::vector<std::string> written;
    for (const std::string& dir : dirs)
        for (const std::string& f : list_dir(d.path() / "dirs" / dir))
            written.push_back(dir + "/" + f);
    const bool every =
        r.code == 0 &&
        written == (std::vector<std::string>{"f0000/img.png", "f0001/img.png", "f0002/img.png"});
    const bool none = r.code == 2 && written.empty();
    CHECK((every || none));
}
