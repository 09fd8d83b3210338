// `deformray sweep` from outside: the table, the JSON and CSV files agree with each other and with
// what each policy must do; the ideal row is recomputed from the refit and rebuild rows; a damaged
// tree is caught as a mismatch (exit 3); -o writes every policy's frames, pixel-identical across
// policies; --repeat; bad policies and frame ranges.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <stdexcept>

#include "io/json.h"
#include "render_support.h"

using namespace drtest;
using dr::Json;

namespace {

Json parse_json_file(const std::string& path) {
    return dr::parse_json(read_text(path));
}

// ---- the table on stdout ----

struct TableRow {
    std::string policy;
    unsigned rebuilds = 0;
    double build_s = 0, refit_s = 0, render_s = 0, total_s = 0;
    std::string ratio;  // the /ideal column: a number or "-"
    bool best = false;
};

// The rows between the header (starting with "policy") and the closing "(...)" line.
std::vector<TableRow> parse_table(const std::string& out, std::string* trailer = nullptr) {
    std::vector<TableRow> rows;
    std::istringstream in(out);
    std::string line;
    bool in_table = false;
    while (std::getline(in, line)) {
        if (!in_table) {
            in_table = line.rfind("policy ", 0) == 0;
            continue;
        }
        if (line.rfind("(", 0) == 0) {
            if (trailer) *trailer = line;
            break;
        }
        std::istringstream fields(line);
        TableRow r;
        fields >> r.policy >> r.rebuilds >> r.build_s >> r.refit_s >> r.render_s >> r.total_s >>
            r.ratio;
        if (!fields) throw std::runtime_error("bad table row: " + line);
        r.best = line.find("<- best") != std::string::npos;
        rows.push_back(r);
    }
    return rows;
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

// Non-empty lines of a text file, each split on commas.
std::vector<std::vector<std::string>> read_csv(const std::string& path) {
    std::vector<std::vector<std::string>> rows;
    std::istringstream in(read_text(path));
    std::string line;
    while (std::getline(in, line))
        if (!line.empty()) rows.push_back(split(line, ','));
    return rows;
}

int column(const std::vector<std::string>& header, const std::string& name) {
    for (size_t i = 0; i < header.size(); ++i)
        if (header[i] == name) return int(i);
    FAIL("no column " << name);
    return -1;
}

bool is_hex16(const std::string& s) {
    if (s.size() != 16) return false;
    for (char c : s)
        if (!std::isxdigit(static_cast<unsigned char>(c))) return false;
    return true;
}

std::string seq_output() {
    return "pattern = \"unused/f.####.png\"\nwidth = 48\nheight = 36\nsamples = 1";
}

// Trees of animated_sequence(): blob and ring are animated, ground is static, plus the top tree.
constexpr unsigned kTrees = 4, kAnimatedTrees = 3;

CliResult sweep(const TempDir& d, const std::string& seq, const std::string& flags) {
    return run_deformray(d, "sweep " + sq(seq) + " " + flags);
}

}  // namespace

TEST_CASE("sweep: six policies on an animated sequence, table, JSON and CSV agree", "[sweep]") {
    TempDir d;
    const int frames = 6;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), frames, "refit"));
    const std::vector<std::string> policies = {"refit",      "rebuild", "every:2",
                                               "volume:1.2", "sah:1.2", "auto"};
    const std::string json = d.file("sweep.json"), csv = d.file("sweep.csv");
    const CliResult r = sweep(d, seq,
                              "--policies refit,rebuild,every:2,volume:1.2,sah:1.2,auto "
                              "--threads 2 -q --json " +
                                  sq(json) + " --csv " + sq(csv));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    REQUIRE(r.code == 0);
    CHECK(r.err.empty());  // -q: no progress lines

    // The table: one row per policy, in the order given, exactly one marked best.
    std::string trailer;
    std::vector<TableRow> rows;
    REQUIRE_NOTHROW(rows = parse_table(r.out, &trailer));
    REQUIRE(rows.size() == policies.size() + 1);  // and the ideal, last and never best
    CHECK(rows.back().policy == "ideal");
    CHECK_FALSE(rows.back().best);
    rows.pop_back();
    int best_rows = 0, best_index = -1;
    for (size_t i = 0; i < rows.size(); ++i) {
        CHECK(rows[i].policy == policies[i]);
        if (rows[i].best) {
            ++best_rows;
            best_index = int(i);
        }
    }
    CHECK(best_rows == 1);
    CHECK_THAT(trailer, Catch::Contains("one run"));

    // Rebuild counts (tree builds over all trees): frame 0 builds the four trees under every
    // policy; after that only the three animated trees are touched.
    const std::map<std::string, unsigned> count = [&] {
        std::map<std::string, unsigned> m;
        for (const TableRow& row : rows) m[row.policy] = row.rebuilds;
        return m;
    }();
    CHECK(count.at("refit") == kTrees);
    CHECK(count.at("rebuild") == kTrees + kAnimatedTrees * (frames - 1));
    CHECK(count.at("rebuild") >= unsigned(frames));
    CHECK(count.at("every:2") == kTrees + kAnimatedTrees * ((frames - 1) / 2));
    for (const auto& [name, n] : count) {
        INFO(name);
        CHECK(n >= count.at("refit"));  // refit's is the least possible
        CHECK(n <= count.at("rebuild"));
    }

    // The JSON file parses and says the same.
    Json doc;
    REQUIRE_NOTHROW(doc = parse_json_file(json));
    REQUIRE(doc.type == Json::Type::object);
    CHECK(doc.at("sequence").text == seq);
    CHECK(doc.at("repeat").number == 1);
    const Json& list = doc.at("policies");
    REQUIRE(list.type == Json::Type::array);
    REQUIRE(list.items.size() == policies.size() + 1);
    CHECK(list.items.back().at("policy").text == "ideal");
    std::vector<std::vector<std::string>> hashes(policies.size());
    int json_best = 0;
    for (size_t p = 0; p < policies.size(); ++p) {
        const Json& pol = list.items[p];
        INFO("policy " << policies[p]);
        CHECK(pol.at("policy").text == policies[p]);
        CHECK(pol.at("rebuilds").number == double(count.at(policies[p])));
        REQUIRE(pol.at("best").type == Json::Type::boolean);
        if (pol.at("best").boolean) {
            ++json_best;
            CHECK(int(p) == best_index);
        }
        const Json& fr = pol.at("frames");
        REQUIRE(fr.type == Json::Type::array);
        REQUIRE(fr.items.size() == size_t(frames));
        for (int f = 0; f < frames; ++f) {
            const Json& row = fr.items[f];
            INFO("frame " << f);
            CHECK(row.at("frame").number == f);
            const std::string action = row.at("action").text;
            CHECK((action == "build" || action == "refit"));
            if (f == 0 || policies[p] == "rebuild") CHECK(action == "build");
            if (f > 0 && policies[p] == "refit") CHECK(action == "refit");
            if (policies[p] == "every:2") CHECK(action == (f % 2 == 0 ? "build" : "refit"));
            CHECK(is_hex16(row.at("image_hash").text));
            hashes[p].push_back(row.at("image_hash").text);
        }
    }
    CHECK(json_best == 1);
    // Every policy rendered the same images; the animation makes the frames differ.
    for (size_t p = 1; p < policies.size(); ++p) {
        INFO("policy " << policies[p]);
        CHECK(hashes[p] == hashes[0]);
    }
    CHECK(hashes[0].front() != hashes[0].back());

    // The CSV files: one row per policy, one per policy and frame.
    const auto table = read_csv(csv);
    REQUIRE(table.size() == 1 + policies.size() + 1);
    CHECK(table.back()[0] == "ideal");
    const int c_policy = column(table[0], "policy"), c_rebuilds = column(table[0], "rebuilds"),
              c_best = column(table[0], "best");
    int csv_best = 0;
    for (size_t p = 0; p < policies.size(); ++p) {
        INFO("csv row " << p + 1);
        REQUIRE(table[p + 1].size() == table[0].size());
        CHECK(table[p + 1][c_policy] == policies[p]);
        CHECK(table[p + 1][c_rebuilds] == std::to_string(count.at(policies[p])));
        csv_best += table[p + 1][c_best] == "1";
        if (table[p + 1][c_best] == "1") CHECK(int(p) == best_index);
    }
    CHECK(csv_best == 1);
    const std::string frames_csv = d.file("sweep.frames.csv");
    REQUIRE(fs::exists(frames_csv));
    const auto per_frame = read_csv(frames_csv);
    REQUIRE(per_frame.size() == 1 + (policies.size() + 1) * frames);
    const int c_p = column(per_frame[0], "policy"), c_f = column(per_frame[0], "frame"),
              c_h = column(per_frame[0], "image_hash");
    for (size_t p = 0; p < policies.size(); ++p)
        for (int f = 0; f < frames; ++f) {
            const auto& row = per_frame[1 + p * frames + f];
            INFO("policy " << policies[p] << " frame " << f);
            REQUIRE(row.size() == per_frame[0].size());
            CHECK(row[c_p] == policies[p]);
            CHECK(row[c_f] == std::to_string(f));
            CHECK(row[c_h] == hashes[p][f]);
            CHECK(row[c_h] == hashes[0][f]);
        }
}

TEST_CASE("sweep: a damaged tree is reported as a mismatch with exit 3", "[sweep]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), 6, "refit"));
    const std::string json = d.file("broken.json");
    const std::string flags = "--policies refit,rebuild --frames 1:3 -q --json " + sq(json);

    const CliResult broken = sweep(d, seq, flags + " --test-break-tree rebuild");
    {
        INFO("stdout:\n" << broken.out << "\nstderr:\n" << broken.err);
        CHECK(broken.code == 3);
        CHECK(count_lines(broken.err) == 1);
        // The first frame of the range already differs: it names that frame, not an index.
        CHECK_THAT(broken.err, Catch::Contains("frame 1 ") && Catch::Contains("'refit'") &&
                                   Catch::Contains("'rebuild'"));
        CHECK(broken.out.find("<- best") == std::string::npos);  // no table for a failed check
        CHECK_FALSE(fs::exists(json));
    }
    const CliResult fine = sweep(d, seq, flags);
    INFO("stdout:\n" << fine.out << "\nstderr:\n" << fine.err);
    CHECK(fine.code == 0);
    CHECK(fine.err.empty());
    CHECK(fs::exists(json));
}

TEST_CASE("sweep: -o writes every policy's frames, pixel-identical across policies", "[sweep]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), 6, "refit"));
    const fs::path out = d.path() / "frames";
    const CliResult r = sweep(
        d, seq,
        "--policies refit,every:2,volume:1.5+every:3,auto --frames 2:4 -q -o " + sq(out.string()));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    REQUIRE(r.code == 0);
    const std::vector<std::string> dirs = {"refit", "every_2", "volume_1.5_every_3", "auto"};
    std::vector<std::string> sorted = dirs;
    std::sort(sorted.begin(), sorted.end());
    CHECK(list_dir(out) == sorted);
    const std::vector<std::string> names = {"frame.0002.png", "frame.0003.png", "frame.0004.png"};
    for (const std::string& dir : dirs) {
        INFO(dir);
        CHECK(list_dir(out / dir) == names);  // nothing else, no temporaries left behind
    }
    for (const std::string& name : names) {
        const Pixels ref = read_pixels((out / "refit" / name).string());
        REQUIRE(ref.ok);
        CHECK(ref.width == 48);
        CHECK(ref.height == 36);
        for (size_t k = 1; k < dirs.size(); ++k) {
            INFO(dirs[k] << "/" << name);
            CHECK(same_pixels(read_pixels((out / dirs[k] / name).string()), ref));
        }
    }
    // The frames show the animation (so identical pixels across policies mean something).
    CHECK_FALSE(same_pixels(read_pixels((out / "refit" / names.front()).string()),
                            read_pixels((out / "refit" / names.back()).string())));
}

TEST_CASE("sweep: --repeat 3 runs each policy three times, interleaved and rotated", "[sweep]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), 4, "refit"));
    const std::string json = d.file("r.json");
    const CliResult r = sweep(d, seq,
                              "--policies refit,auto,every:2 --frames 0:2 --repeat 3 --clock cpu "
                              "--json " +
                                  sq(json));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    REQUIRE(r.code == 0);
    std::string trailer;
    std::vector<TableRow> rows;
    REQUIRE_NOTHROW(rows = parse_table(r.out, &trailer));
    REQUIRE(rows.size() == 3);
    CHECK(rows[0].policy == "refit");
    CHECK(rows[0].rebuilds == kTrees);
    CHECK(rows[2].rebuilds == kTrees + kAnimatedTrees);  // every:2 over frames 0..2
    CHECK_THAT(trailer, Catch::Contains("median of 3 interleaved runs"));
    CHECK_THAT(trailer, Catch::Contains("process CPU time"));
    // The progress lines give the order the runs were made in: each round rotated by one.
    const char* order[] = {"1/3: refit",   "1/3: auto",    "1/3: every:2",
                           "2/3: auto",    "2/3: every:2", "2/3: refit",
                           "3/3: every:2", "3/3: refit",   "3/3: auto"};
    size_t at = 0;
    for (const char* run : order) {
        INFO(run);
        at = r.err.find(std::string("sweep: run ") + run + "\n", at);
        REQUIRE(at != std::string::npos);
    }
    Json doc;
    REQUIRE_NOTHROW(doc = parse_json_file(json));
    CHECK(doc.at("repeat").number == 3);
    CHECK(doc.at("clock").text == "cpu");
    REQUIRE(doc.at("policies").items.size() == 3);
    for (const Json& p : doc.at("policies").items) CHECK(p.at("frames").items.size() == 3);
}

TEST_CASE("sweep: bad policies and frame ranges are input errors with exit 2", "[sweep]") {
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), 6, "refit"));
    SECTION("an unknown policy in the list is quoted") {
        for (const std::string bad : {"bogus", "every:2+sometimes"}) {
            const std::string rule = bad == "bogus" ? "bogus" : "sometimes";
            const CliResult r = sweep(d, seq, "--policies refit," + bad + ",auto -q");
            INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
            CHECK(r.code == 2);
            CHECK(count_lines(r.err) == 1);
            CHECK_THAT(r.err, Catch::Contains("'" + rule + "'"));
            CHECK(r.out.empty());
        }
    }
    SECTION("frames outside the sequence") {
        for (const std::string frames : {"0:6", "-1:2", "3:1"}) {
            const CliResult r = sweep(d, seq, "--policies refit,auto -q --frames=" + frames);
            INFO("--frames " << frames << "\nstdout:\n" << r.out << "\nstderr:\n" << r.err);
            CHECK(r.code == 2);
            CHECK(count_lines(r.err) == 1);
            CHECK_THAT(r.err, Catch::Contains("--frames"));
            CHECK(r.out.empty());
        }
        // The last frame itself is inside.
        const CliResult last = sweep(d, seq, "--policies refit -q --frames 5:5");
        INFO(last.err);
        CHECK(last.code == 0);
    }
}

TEST_CASE("sweep: the JSON file stays valid for a sequence path with a quote or backslash",
          "[sweep]") {
    // A legal Linux path: write_json prints the sequence path into a JSON string unescaped.
    TempDir d;
    fs::create_directories(d.path() / "odd \"name\" \\dir");
    const std::string seq = (d.path() / "odd \"name\" \\dir" / "anim.toml").string();
    {
        std::ofstream o(seq);
        o << animated_sequence(seq_output(), 2, "refit");
    }
    const std::string json = d.file("odd.json");
    const CliResult r = sweep(d, seq, "--policies refit -q --frames 0:0 --json " + sq(json));
    INFO("stderr:\n" << r.err);
    REQUIRE(r.code == 0);
    Json doc;
    INFO("json:\n" << read_text(json));
    REQUIRE_NOTHROW(doc = parse_json_file(json));
    CHECK(doc.at("sequence").text == seq);
}

namespace {

const Json& entry(const Json& doc, const std::string& policy) {
    for (const Json& p : doc.at("policies").items)
        if (p.at("policy").text == policy) return p;
    throw std::runtime_error("no policy " + policy);
}

// Per-frame figures as printed have four decimals (ms), totals six (s): half a unit each.
constexpr double kFrameRound = 0.5e-4, kTotalRound = 0.5e-6;

// The ideal's definition, recomputed from the refit and rebuild rows of the JSON: the cheaper
// first build, then refit's refit times, and rebuild's render times of every frame, in ms.
double ideal_ms_from_rows(const Json& doc) {
    const auto& refit = entry(doc, "refit").at("frames").items;
    const auto& rebuild = entry(doc, "rebuild").at("frames").items;
    double ms = std::min(refit[0].at("build_ms").number, rebuild[0].at("build_ms").number);
    for (size_t i = 1; i < refit.size(); ++i) ms += refit[i].at("refit_ms").number;
    for (const Json& row : rebuild) ms += row.at("render_ms").number;
    return ms;
}

// The ratio q printed for total t over ideal i lies within what their rounding allows.
void check_ratio(double q, double t, double i) {
    const double lo = (t - kTotalRound) / (i + kTotalRound) - kTotalRound;
    const double hi = (t + kTotalRound) / (i - kTotalRound) + kTotalRound;
    CHECK(q >= lo);
    CHECK(q <= hi);
}

}  // namespace

TEST_CASE("sweep: the ideal row is the defined sum of the refit and rebuild frames", "[sweep]") {
    const int repeat = GENERATE(1, 3);
    INFO("--repeat " << repeat);
    TempDir d;
    const int frames = 6;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), frames, "refit"));
    const std::string json = d.file("s.json"), csv = d.file("s.csv");
    const std::vector<std::string> policies = {"every:2", "rebuild", "auto", "refit"};
    const CliResult r =
        sweep(d, seq,
              "--policies every:2,rebuild,auto,refit --clock cpu -q --repeat " +
                  std::to_string(repeat) + " --json " + sq(json) + " --csv " + sq(csv));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    REQUIRE(r.code == 0);
    Json doc;
    REQUIRE_NOTHROW(doc = parse_json_file(json));
    const Json& ideal = entry(doc, "ideal");
    CHECK(doc.at("policies").items.back().at("policy").text == "ideal");
    CHECK_FALSE(ideal.at("best").boolean);
    CHECK(ideal.at("ratio_to_ideal").number == 1);

    // Its total, recomputed from the policies' per-frame rows and from its own.
    const auto& rows = ideal.at("frames").items;
    REQUIRE(rows.size() == size_t(frames));
    double own_ms = 0;
    for (const Json& row : rows) {
        CHECK(row.at("image_hash").type == Json::Type::null);  // it renders nothing
        own_ms +=
            row.at("build_ms").number + row.at("refit_ms").number + row.at("render_ms").number;
    }
    const double total_ms = ideal.at("total_s").number * 1e3;
    const double tol_ms = 3 * frames * kFrameRound + kTotalRound * 1e3;
    CHECK(std::abs(total_ms - ideal_ms_from_rows(doc)) <= tol_ms);
    CHECK(std::abs(total_ms - own_ms) <= tol_ms);

    // Every policy's ratio is its total over the ideal's, in the JSON, the CSV and the table.
    std::vector<TableRow> table;
    REQUIRE_NOTHROW(table = parse_table(r.out));
    REQUIRE(table.size() == policies.size() + 1);
    CHECK(table.back().policy == "ideal");
    CHECK(table.back().ratio == "1.000");
    const auto csv_rows = read_csv(csv);
    REQUIRE(csv_rows.size() == policies.size() + 2);
    const int c_ratio = column(csv_rows[0], "ratio_to_ideal"), c_best = column(csv_rows[0], "best");
    CHECK(csv_rows.back()[0] == "ideal");
    CHECK(csv_rows.back()[c_best] == "0");
    CHECK(std::stod(csv_rows.back()[c_ratio]) == 1);
    for (size_t p = 0; p < policies.size(); ++p) {
        INFO(policies[p]);
        const Json& e = entry(doc, policies[p]);
        const double q = e.at("ratio_to_ideal").number;
        check_ratio(q, e.at("total_s").number, ideal.at("total_s").number);
        CHECK(std::abs(std::stod(csv_rows[p + 1][c_ratio]) - q) <= 1e-12);
        CHECK(table[p].policy == policies[p]);
        CHECK(std::abs(std::stod(table[p].ratio) - q) <= 0.5e-3 + 1e-9);
    }

    // The per-frame CSV has the ideal's rows too, with no image hash.
    const auto per_frame = read_csv(d.file("s.frames.csv"));
    REQUIRE(per_frame.size() == 1 + (policies.size() + 1) * frames);
    const int c_h = column(per_frame[0], "image_hash");
    for (int f = 0; f < frames; ++f) {
        const auto& row = per_frame[1 + policies.size() * frames + f];
        CHECK(row[0] == "ideal");
        CHECK(row[1] == std::to_string(f));
        CHECK(row[c_h].empty());
    }

    // True by construction, not by measurement: the ideal's build is the cheaper first build,
    // at most either policy's builds (a median over runs of sums, each at least its first
    // frame's). With one run, its render is rebuild's render and its refit at most refit's.
    // Its total against either policy's is a measurement, so it is not asserted.
    const Json& refit = entry(doc, "refit");
    const Json& rebuild = entry(doc, "rebuild");
    const double build_s = ideal.at("build_s").number;
    CHECK(build_s <= refit.at("build_s").number + 2 * kTotalRound);
    CHECK(build_s <= rebuild.at("build_s").number + 2 * kTotalRound);
    if (repeat == 1) {
        CHECK(std::abs(ideal.at("render_s").number - rebuild.at("render_s").number) <=
              2 * kTotalRound);
        CHECK(ideal.at("refit_s").number <= refit.at("refit_s").number + 2 * kTotalRound);
    }
}

TEST_CASE("sweep: without refit or rebuild in the list there is no ideal row, and a line says why",
          "[sweep]") {
    const std::string list = GENERATE(std::string("refit,every:2"), std::string("auto,rebuild"));
    INFO("--policies " << list);
    TempDir d;
    const std::string seq = d.write("anim.toml", animated_sequence(seq_output(), 4, "refit"));
    const std::string json = d.file("s.json"), csv = d.file("s.csv");
    const CliResult r =
        sweep(d, seq, "--policies " + list + " -q --json " + sq(json) + " --csv " + sq(csv));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    REQUIRE(r.code == 0);
    CHECK(r.err.empty());
    // Only the policies asked for are run: no others are added for the bound.
    std::vector<TableRow> rows;
    REQUIRE_NOTHROW(rows = parse_table(r.out));
    REQUIRE(rows.size() == 2);
    CHECK(rows[0].policy + "," + rows[1].policy == list);
    for (const TableRow& row : rows) CHECK(row.ratio == "-");
    CHECK_THAT(r.out, Catch::Contains("no ideal row") && Catch::Contains("refit and rebuild"));
    Json doc;
    REQUIRE_NOTHROW(doc = parse_json_file(json));
    REQUIRE(doc.at("policies").items.size() == 2);
    for (const Json& p : doc.at("policies").items)
        CHECK(p.at("ratio_to_ideal").type == Json::Type::null);
    const auto table = read_csv(csv);
    REQUIRE(table.size() == 3);
    const int c_ratio = column(table[0], "ratio_to_ideal");
    for (size_t i = 1; i < table.size(); ++i) CHECK(table[i][c_ratio].empty());
    CHECK(read_csv(d.file("s.frames.csv")).size() == 1 + 2 * 4);
}
