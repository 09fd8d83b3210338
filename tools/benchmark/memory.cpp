#include "memory.h"

#include <malloc.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>

extern char** environ;

namespace dr::bench {

namespace {

// A "Vm...:  N kB" line of /proc/self/status, in bytes; 0 if absent.
uint64_t status_bytes(const std::string& key) {
    std::ifstream in("/proc/self/status");
    for (std::string line; std::getline(in, line);)
        if (line.compare(0, key.size(), key) == 0 && line.size() > key.size() &&
            line[key.size()] == ':')
            return std::stoull(line.substr(key.size() + 1)) * 1024;
    return 0;
}

// "5" to clear_refs resets VmHWM to VmRSS (Linux 4.0 on).
bool reset_peak() {
    std::ofstream out("/proc/self/clear_refs");
    out << "5";
    out.flush();
    return bool(out);
}

template <class T>
MemoryComponent held(std::string name, const std::vector<T>& v) {
    return {std::move(name), uint64_t(v.capacity() * sizeof(T)), false};
}

template <class T>
MemoryComponent input(std::string name, const std::vector<T>& v) {
    return {std::move(name), uint64_t(v.capacity() * sizeof(T)), true};
}

double mb(uint64_t bytes) {
    return double(bytes) / 1048576.0;
}

}  // namespace

const MemoryPhase* MemoryReport::phase(const std::string& name) const {
    for (const MemoryPhase& p : phases)
        if (p.name == name) return &p;
    return nullptr;
}

MemoryBaseline::MemoryBaseline() {
    malloc_trim(0);
    reset_ = reset_peak();
    base_ = status_bytes("VmRSS");
}

uint64_t MemoryBaseline::peak_above() const {
    const uint64_t peak = status_bytes("VmHWM");
    return peak > base_ ? peak - base_ : 0;
}

uint64_t MemoryBaseline::held_above() const {
    const uint64_t now = status_bytes("VmRSS");
    return now > base_ ? now - base_ : 0;
}

std::vector<MemoryComponent> deformray_components(const TriangleMesh& mesh, const Bvh& bvh,
                                                  const MeshTraceTree& trace,
                                                  const BuildWorkspace& ws) {
    return {
        input("mesh indices (TriangleMesh::indices)", mesh.indices),
        input("mesh rest positions (TriangleMesh::rest)", mesh.rest),
        input("mesh current positions (TriangleMesh::current)", mesh.current),
        held("binary tree nodes (Bvh::nodes)", bvh.nodes),
        held("binary tree prim ids (Bvh::prims)", bvh.prims),
        held("wide nodes (WideBvh::nodes)", trace.wide.nodes),
        held("wide slot per binary node (WideBvh::slot_of)", trace.wide.slot_of),
        held("triangle packets (MeshTraceTree::packets)", trace.packets),
        held("leaf triangles (MeshTraceTree::leaf_tris)", trace.leaf_tris),
        held("build workspace refs (BuildWorkspace::refs)", ws.refs),
        held("build workspace slots (BuildWorkspace::slots)", ws.slots),
        held("build workspace used (BuildWorkspace::used)", ws.used),
        held("build workspace remap (BuildWorkspace::remap)", ws.remap),
        held("build workspace boxes (BuildWorkspace::boxes)", ws.boxes),
        held("build workspace keys (BuildWorkspace::keys)", ws.keys),
        held("build workspace key_swap (BuildWorkspace::key_swap)", ws.key_swap),
        held("build workspace digit_counts (BuildWorkspace::digit_counts)", ws.digit_counts),
        held("build workspace leaves_before (BuildWorkspace::leaves_before)", ws.leaves_before),
    };
}

void write_report(std::FILE* out, const MemoryReport& r) {
    const auto per_tri = [&](uint64_t b) { return r.per_triangle(b); };
    std::fprintf(out, "memory-report %s\n", r.engine.c_str());
    std::fprintf(out, "label %s\n", r.label.c_str());
    std::fprintf(out, "triangles %llu\n", static_cast<unsigned long long>(r.triangles));
    std::fprintf(out, "baseline %llu bytes resident\n",
                 static_cast<unsigned long long>(r.baseline));
    std::fprintf(out, "peak-reset %d\n", r.peak_reset ? 1 : 0);
    for (const MemoryPhase& p : r.phases)
        std::fprintf(out,
                     "phase %s peak %llu held %llu bytes above the baseline (%.1f, %.1f per "
                     "triangle)\n",
                     p.name.c_str(), static_cast<unsigned long long>(p.peak_above),
                     static_cast<unsigned long long>(p.held_above), per_tri(p.peak_above),
                     per_tri(p.held_above));
    const auto components = [&](const char* key, const std::vector<MemoryComponent>& list) {
        for (const MemoryComponent& c : list)
            std::fprintf(out, "%s %llu %s %s\n", key, static_cast<unsigned long long>(c.bytes),
                         c.input ? "input" : "held", c.name.c_str());
    };
    components("component", r.components);
    components("component-rebuilt", r.components_rebuilt);
    std::fprintf(out, "end\n");
    std::fflush(out);
}

namespace {

// Reads the fields of one record after its key; false if they do not parse.
bool parse_record(const std::string& key, std::istringstream& in, MemoryReport& r, bool& ended) {
    if (key == "triangles") return bool(in >> r.triangles);
    if (key == "baseline") return bool(in >> r.baseline);
    if (key == "peak-reset") {
        int v = 0;
        if (!(in >> v)) return false;
        r.peak_reset = v != 0;
        return true;
    }
    if (key == "phase") {
        MemoryPhase p;
        std::string peak, held;
        if (!(in >> p.name >> peak >> p.peak_above >> held >> p.held_above)) return false;
        r.phases.push_back(p);
        return peak == "peak" && held == "held";
    }
    if (key == "component" || key == "component-rebuilt") {
        MemoryComponent c;
        std::string kind;
        if (!(in >> c.bytes >> kind)) return false;
        std::getline(in >> std::ws, c.name);
        c.input = kind == "input";
        (key == "component" ? r.components : r.components_rebuilt).push_back(c);
        return kind == "input" || kind == "held";
    }
    if (key == "label") return bool(std::getline(in >> std::ws, r.label));
    if (key == "end") return ended = true;
    return false;
}

}  // namespace

MemoryReport parse_report(const std::string& text, const std::string& engine) {
    std::istringstream lines(text);
    std::string line;
    MemoryReport r;
    if (!std::getline(lines, line) || line != "memory-report " + engine)
        throw std::runtime_error("no memory report of " + engine + " on its stdout");
    r.engine = engine;
    bool ended = false;
    while (!ended && std::getline(lines, line)) {
        std::istringstream in(line);
        std::string key;
        in >> key;
        if (!parse_record(key, in, r, ended))
            throw std::runtime_error("bad line in its report: '" + line + "'");
    }
    if (!ended) throw std::runtime_error("its report ends early (no 'end' line)");
    if (r.triangles == 0 || r.phases.empty())
        throw std::runtime_error("its report has no triangles or no phases");
    return r;
}

std::string run_self(const std::vector<std::string>& args) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    std::vector<std::string> argv_store{"/proc/self/exe"};
    argv_store.insert(argv_store.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& s : argv_store) argv.push_back(s.data());
    argv.push_back(nullptr);
    pid_t pid = 0;
    const int spawned =
        posix_spawn(&pid, "/proc/self/exe", &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (spawned != 0) {
        close(fds[0]);
        throw std::runtime_error(std::string("could not start: ") + std::strerror(spawned));
    }
    std::string out;
    char buf[4096];
    for (;;) {
        const ssize_t n = read(fds[0], buf, sizeof buf);
        if (n > 0)
            out.append(buf, size_t(n));
        else if (n == 0 || errno != EINTR)
            break;
    }
    close(fds[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0)
        if (errno != EINTR)
            throw std::runtime_error(std::string("waitpid: ") + std::strerror(errno));
    if (WIFSIGNALED(status))
        throw std::runtime_error("killed by signal " + std::to_string(WTERMSIG(status)));
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
        throw std::runtime_error("exit status " + std::to_string(WEXITSTATUS(status)));
    return out;
}

void print_memory_table(const std::string& workload, const std::vector<MemoryReport>& reports) {
    if (reports.empty()) return;
    std::printf(
        "\n  peak memory per triangle, %s (%llu triangles): each engine alone in a child "
        "process; bytes per triangle of the resident set above the input mesh (the engine's "
        "geometry buffers, tree and build scratch), its peak after each step in turn (refit: "
        "engines that refit; a rebuild scene is rebuilt every frame)\n",
        workload.c_str(), static_cast<unsigned long long>(reports[0].triangles));
    std::printf("    %-30s %11s %8s %8s %9s %9s %10s\n", "engine", "first build", "+ rays",
                "+ refit", "+ rebuild", "peak MB", "held B/tri");
    const char* steps[] = {"build", "rays", "refit", "rebuild"};
    const int widths[] = {11, 8, 8, 9};
    std::optional<size_t> least, least_held;
    const auto held = [](const MemoryReport& r) { return r.phases.back().held_above; };
    for (size_t i = 0; i < reports.size(); ++i) {
        const MemoryReport& r = reports[i];
        std::printf("    %-30s", r.label.c_str());
        for (int k = 0; k < 4; ++k) {
            if (const MemoryPhase* p = r.phase(steps[k]))
                std::printf(" %*.0f", widths[k], r.per_triangle(p->peak_above));
            else
                std::printf(" %*s", widths[k], "-");
        }
        std::printf(" %9.1f %10.1f\n", mb(r.peak()), r.per_triangle(held(r)));
        if (r.engine.compare(0, 7, "embree-") != 0) continue;
        if (!least || r.peak() < reports[*least].peak()) least = i;
        if (!least_held || held(r) < held(reports[*least_held])) least_held = i;
    }
    if (least && reports[*least].peak() > 0 && held(reports[*least_held]) > 0)
        std::printf("    %-30s %11.3fx peak (against %s), %.3fx held (against %s)\n",
                    "deformray / Embree's least",
                    double(reports[0].peak()) / double(reports[*least].peak()),
                    reports[*least].label.c_str(),
                    double(held(reports[0])) / double(held(reports[*least_held])),
                    reports[*least_held].label.c_str());
    if (std::any_of(reports.begin(), reports.end(),
                    [](const MemoryReport& r) { return !r.peak_reset; }))
        std::printf(
            "    (the kernel refused to reset a child's peak: its figures may include its "
            "set-up's peak)\n");
}

namespace {

void print_component_row(const MemoryReport& r, const std::string& name, uint64_t built,
                         std::optional<uint64_t> rebuilt) {
    std::printf("    %-64s %9.1f %10.1f", name.c_str(), mb(built), r.per_triangle(built));
    if (rebuilt)
        std::printf(" %10.1f\n", r.per_triangle(*rebuilt));
    else
        std::printf(" %10s\n", "-");
}

}  // namespace

void print_components(const MemoryReport& r) {
    if (r.components.empty()) return;
    std::printf(
        "  deformray's memory by component (capacity() x element size; [input]: the mesh, below "
        "the baseline), after the first build and after the rebuild:\n");
    std::printf("    %-64s %9s %10s %10s\n", "component", "MB", "bytes/tri", "rebuilt");
    const bool same_list = r.components_rebuilt.size() == r.components.size();
    uint64_t own = 0, own_rebuilt = 0;
    for (size_t i = 0; i < r.components.size(); ++i) {
        const MemoryComponent& c = r.components[i];
        std::optional<uint64_t> rebuilt;
        if (same_list) rebuilt = r.components_rebuilt[i].bytes;
        print_component_row(r, c.name + (c.input ? " [input]" : ""), c.bytes, rebuilt);
        if (c.input) continue;
        own += c.bytes;
        own_rebuilt += rebuilt.value_or(0);
    }
    print_component_row(r, "sum of deformray's own structures", own,
                        same_list ? std::optional<uint64_t>(own_rebuilt) : std::nullopt);
    const MemoryPhase* built = r.phase("build");
    const MemoryPhase* rebuilt = r.phase("rebuild");
    if (!built || !rebuilt) return;
    print_component_row(r, "measured: resident above the baseline", built->held_above,
                        rebuilt->held_above);
    print_component_row(r, "measured: peak above the baseline", built->peak_above,
                        rebuilt->peak_above);
}

}  // namespace dr::bench
