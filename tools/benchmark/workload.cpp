#include "workload.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <numbers>

#include "anim/procedural.h"
#include "io/mesh_io.h"

namespace dr::bench {

namespace {

constexpr float kPi = std::numbers::pi_v<float>;

// A hash of a triangle id to [0, 1) (splitmix64's finaliser), so a workload needs no RNG state.
float hash01(uint64_t x) {
    x += 0x9e3779b97f4a7c15ull;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
    x ^= x >> 31;
    return float(x >> 40) * 0x1p-24f;
}

// The Loop steps (each multiplies the triangles by four) that bring `triangles` nearest a
// million, nearest as a ratio, so that overshooting and falling short weigh alike.
int steps_near_million(size_t triangles) {
    const auto distance = [triangles](int steps) {
        return std::abs(std::log(double(triangles) * std::pow(4.0, steps) / 1e6));
    };
    int best = 0;
    for (int s = 1; s <= 4; ++s)
        if (distance(s) < distance(best)) best = s;
    return best;
}

TriangleMesh load_base(const std::string& path) {
    if (!std::filesystem::exists(path))
        throw InputError(path + ": no such mesh file (tools/get-meshes.sh fetches the meshes)");
    return load_mesh(path);
}

TriangleMesh load_subdivided(const std::string& path, int steps) {
    return loop_subdivide(load_base(path), steps, path);
}

std::string describe_mesh(const std::string& path, int steps) {
    return std::filesystem::path(path).filename().string() + ", Loop-subdivided " +
           std::to_string(steps) + "x";
}

void finish(Workload& w) {
    w.mesh.current = w.mesh.rest;
    w.mesh.current.push_back(glm::vec3(0));  // the pad Embree may read; never indexed
    w.rest_box = Aabb{};
    for (const glm::vec3& p : w.mesh.rest) w.rest_box.grow(p);
    w.diag = glm::length(w.rest_box.extent());
}

// W1: a sine along x lifts y; x is taken from the rest pose.
//   p.y += 0.1 * diag * sin(6 * (x - xmin) / (xmax - xmin) + 2 * pi * f / F)
void make_w1(Workload& w) {
    const float xmin = w.rest_box.min.x, xext = w.rest_box.extent().x;
    const float amp = 0.1f * w.diag;
    w.deform = [xmin, xext, amp](TriangleMesh& m, float f, int frames) {
        const float phase = 2.f * kPi * float(f) / float(frames);
        tbb::parallel_for(size_t(0), m.rest.size(), [&](size_t i) {
            glm::vec3 p = m.rest[i];
            p.y += amp * std::sin(6.f * (p.x - xmin) / xext + phase);
            m.current[i] = p;
        });
    };
}

// Explode: the mesh unwelded; every triangle moves along its rest normal by
// 0.05 * diag * s * f / (F - 1), s in [0.5, 1.5) hashed from the triangle id.
void make_explode(Workload& w) {
    const size_t n = w.mesh.triangle_count();
    auto normals = std::make_shared<std::vector<glm::vec3>>(n);
    auto speeds = std::make_shared<std::vector<float>>(n);
    for (size_t t = 0; t < n; ++t) {
        const glm::uvec3 v = w.mesh.indices[t];
        const glm::vec3 c =
            glm::cross(w.mesh.rest[v.y] - w.mesh.rest[v.x], w.mesh.rest[v.z] - w.mesh.rest[v.x]);
        const float len = glm::length(c);
        (*normals)[t] = len > 0 ? c / len : glm::vec3(0);
        (*speeds)[t] = 0.5f + hash01(t);
    }
    const float reach = 0.05f * w.diag;
    w.deform = [normals, speeds, reach](TriangleMesh& m, float f, int frames) {
        const float s = frames > 1 ? float(f) / float(frames - 1) : 0.f;
        tbb::parallel_for(size_t(0), m.indices.size(), [&](size_t t) {
            const glm::vec3 d = (*normals)[t] * (reach * s * (*speeds)[t]);
            const glm::uvec3 v = m.indices[t];
            for (int k = 0; k < 3; ++k) m.current[v[k]] = m.rest[v[k]] + d;
        });
    };
}

// Twist: rotation about the vertical axis through the rest centre by
// pi * (y - yc) / (ymax - ymin) * f / (F - 1): half a turn between bottom and top at the end.
void make_twist(Workload& w) {
    const glm::vec3 c = w.rest_box.center();
    const float yext = w.rest_box.extent().y;
    w.deform = [c, yext](TriangleMesh& m, float f, int frames) {
        const float s = frames > 1 ? float(f) / float(frames - 1) : 0.f;
        tbb::parallel_for(size_t(0), m.rest.size(), [&](size_t i) {
            const glm::vec3 p = m.rest[i];
            const float a = kPi * s * (p.y - c.y) / yext;
            const float cs = std::cos(a), sn = std::sin(a);
            const float dx = p.x - c.x, dz = p.z - c.z;
            m.current[i] = {c.x + cs * dx - sn * dz, p.y, c.z + sn * dx + cs * dz};
        });
    };
}

}  // namespace

const std::vector<std::string>& workload_names() {
    static const std::vector<std::string> names{"w1", "explode", "twist", "explode-1m", "twist-1m"};
    return names;
}

// The -1m workloads move like explode and twist on a mesh subdivided to about a million
// triangles, where a rebuild costs much and refit's degradation matters most.
Workload make_workload(const std::string& name, const std::string& mesh_path, int subdiv) {
    Workload w;
    w.name = name;
    const bool big = name == "explode-1m" || name == "twist-1m";
    int steps = subdiv;
    if (steps < 0 && big) steps = steps_near_million(load_base(mesh_path).triangle_count());
    if (name == "w1") {
        if (steps < 0) steps = 2;
        w.mesh = load_subdivided(mesh_path, steps);
        w.description = describe_mesh(mesh_path, steps) + "; y += 0.1 diag sin(6 x' + 2 pi f/F)";
        finish(w);
        make_w1(w);
    } else if (name == "explode" || name == "explode-1m") {
        if (steps < 0) steps = 1;
        w.mesh = anim::unweld(load_subdivided(mesh_path, steps));
        w.description = describe_mesh(mesh_path, steps) +
                        ", unwelded; triangles fly along their normals, up to 0.075 diag";
        finish(w);
        make_explode(w);
    } else if (name == "twist" || name == "twist-1m") {
        if (steps < 0) steps = 1;
        w.mesh = load_subdivided(mesh_path, steps);
        w.description =
            describe_mesh(mesh_path, steps) + "; twist about y, up to pi over the height";
        finish(w);
        make_twist(w);
    } else {
        throw InputError("--workload: '" + name +
                         "': expected w1, explode, twist, explode-1m or twist-1m");
    }
    return w;
}

uint64_t parse_count(const std::string& item, const std::string& field) {
    size_t used = 0;
    double value = 0;
    try {
        value = std::stod(item, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    const std::string suffix = used ? item.substr(used) : "";
    const double scale = suffix.empty()                     ? 1
                         : (suffix == "k" || suffix == "K") ? 1e3
                         : (suffix == "m" || suffix == "M") ? 1e6
                                                            : 0;
    if (!used || scale == 0 || !(value * scale >= 8) || value * scale > 4e9)
        throw InputError(field + ": '" + item + "': expected a count such as 100k or 1M (8 to 4G)");
    return uint64_t(value * scale);
}

// The tube (minor) circle gets a third of the rings of the major circle, roughly matching their
// circumferences so triangles stay near square.
TriangleMesh make_bench_torus(uint64_t triangles) {
    const double quads = double(triangles) / 2;
    const uint32_t nv = std::max(2u, uint32_t(std::lround(std::sqrt(quads / 3))));
    const uint32_t nu = std::max(2u, uint32_t(std::lround(quads / nv)));
    return make_torus(1.f, 0.3f, nu, nv);
}

// Local motion that keeps the topology, the situation refit is for.
void apply_wave(TriangleMesh& mesh, float t) {
    constexpr float kAmplitude = 0.05f, kWavelength = 0.5f;
    const float k = 2.f * kPi / kWavelength;
    tbb::parallel_for(size_t(0), mesh.rest.size(), [&](size_t i) {
        const glm::vec3 p = mesh.rest[i];
        mesh.current[i] = p + glm::vec3(0, kAmplitude * std::sin(k * p.x - t), 0);
    });
}

Workload make_torus_workload(uint64_t triangles) {
    Workload w;
    w.mesh = make_bench_torus(triangles);
    w.name = "torus-" + std::to_string(w.mesh.triangle_count());
    w.description = "procedural torus (the scaling benchmark's); a wave along x lifts y";
    finish(w);
    w.deform = [](TriangleMesh& m, float f, int frames) {
        apply_wave(m, 2.f * kPi * float(f) / float(std::max(frames, 1)));
    };
    return w;
}

}  // namespace dr::bench
