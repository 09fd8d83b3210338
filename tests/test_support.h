#pragma once
// Helpers shared by the tests: temporary directories, the independent oracles (brute-force
// tracing, boxes recomputed from scratch over a subtree), option sets and small mesh makers.
#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "geom/mesh.h"
#include "geom/triangle.h"
#include "trace/mesh_trace_tree.h"
#include "trace/simd_isa.h"

namespace drtest {

// A fresh directory under the system temp dir, unique per process and instance; removed with
// everything in it when the object goes away.
class TempDir {
  public:
    TempDir() {
        static int counter = 0;
        std::random_device rd;
        path_ = std::filesystem::temp_directory_path() /
                ("deformray-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) +
                 "-" + std::to_string(rd()));
        std::filesystem::create_directories(path_);
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path_, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;

    const std::filesystem::path& path() const { return path_; }
    std::string file(const std::string& name) const { return (path_ / name).string(); }
    // Writes `content` to a file in the directory and returns its path.
    std::string write(const std::string& name, const std::string& content) const {
        const std::string p = file(name);
        std::ofstream out(p, std::ios::binary);
        out << content;
        out.close();
        REQUIRE(out.good());
        return p;
    }

  private:
    std::filesystem::path path_;
};

inline std::string read_text(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

inline bool same_bits(const dr::Aabb& a, const dr::Aabb& b) {
    return std::memcmp(&a, &b, sizeof(dr::Aabb)) == 0;
}

// The same nodes and primitive order, bit for bit.
inline bool same_bits(const dr::Bvh& a, const dr::Bvh& b) {
    return a.prims == b.prims && a.nodes.size() == b.nodes.size() &&
           std::memcmp(a.nodes.data(), b.nodes.data(), a.nodes.size() * sizeof(dr::Node)) == 0;
}

inline std::string describe(const dr::Aabb& b) {
    std::ostringstream s;
    s.precision(9);
    s << "[" << b.min.x << " " << b.min.y << " " << b.min.z << " .. " << b.max.x << " " << b.max.y
      << " " << b.max.z << "]";
    return s.str();
}

// The oracle of refit: the box of a node recomputed from scratch, as the union of triangle_box of
// every triangle in the node's subtree (walked here, independently of refit and the validator).
inline dr::Aabb subtree_box(const dr::Bvh& bvh, const dr::TriangleMesh& mesh, uint32_t root) {
    dr::Aabb box;
    std::vector<uint32_t> stack{root};
    while (!stack.empty()) {
        const dr::Node& n = bvh.nodes[stack.back()];
        stack.pop_back();
        if (n.count > 0) {
            for (uint32_t k = 0; k < n.count; ++k) {
                const glm::uvec3 t = mesh.indices[bvh.prims[n.first + k]];
                box.grow(dr::triangle_box(mesh.current[t.x], mesh.current[t.y], mesh.current[t.z]));
            }
        } else {
            stack.push_back(n.first);
            stack.push_back(n.first + 1);
        }
    }
    return box;
}

// Brute force over every triangle, with the tie rule of dr::closer (smaller t; equal t, lower id).
inline dr::Hit brute_closest(const dr::TriangleMesh& mesh, const dr::Ray& ray) {
    const dr::ShearedRay sr(ray);
    dr::Hit best;
    for (uint32_t p = 0; p < mesh.triangle_count(); ++p) {
        const glm::uvec3 t = mesh.indices[p];
        dr::TriangleHit th;
        if (dr::intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z],
                                   ray.tmax, th) &&
            dr::closer(th.t, p, best))
            best = {th.t, p, th.u, th.v};
    }
    return best;
}

inline bool brute_any(const dr::TriangleMesh& mesh, const dr::Ray& ray) {
    const dr::ShearedRay sr(ray);
    for (uint32_t p = 0; p < mesh.triangle_count(); ++p) {
        const glm::uvec3 t = mesh.indices[p];
        dr::TriangleHit th;
        if (dr::intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z],
                                   ray.tmax, th))
            return true;
    }
    return false;
}

inline std::string name_of(const dr::BuildOptions& o) {
    return std::string(dr::to_string(o.strategy)) + " leaf " + std::to_string(o.leaf_size) +
           " bins " + std::to_string(o.sah_bins);
}

// Both builders at each of the given leaf sizes.
inline std::vector<dr::BuildOptions> option_sets(std::initializer_list<int> leaf_sizes) {
    std::vector<dr::BuildOptions> out;
    for (dr::SplitStrategy s : {dr::SplitStrategy::midpoint, dr::SplitStrategy::sah})
        for (int leaf : leaf_sizes) {
            dr::BuildOptions o;
            o.strategy = s;
            o.leaf_size = leaf;
            out.push_back(o);
        }
    return out;
}

inline dr::TriangleMesh from_arrays(std::vector<glm::vec3> verts, std::vector<glm::uvec3> idx) {
    dr::TriangleMesh m;
    m.rest = std::move(verts);
    m.current = m.rest;
    m.indices = std::move(idx);
    return m;
}

// Every triangle gets its own three vertices (same ids, same positions).
inline dr::TriangleMesh unweld(const dr::TriangleMesh& in) {
    std::vector<glm::vec3> v;
    std::vector<glm::uvec3> f;
    for (const glm::uvec3& t : in.indices) {
        const uint32_t b = uint32_t(v.size());
        v.push_back(in.rest[t.x]);
        v.push_back(in.rest[t.y]);
        v.push_back(in.rest[t.z]);
        f.push_back({b, b + 1, b + 2});
    }
    return from_arrays(std::move(v), std::move(f));
}

// A welded (n+1) x (n+1) grid of vertices over [0, 1]^2 at z = height(x, y), two triangles per
// cell; vertex (i, j) has id j * (n + 1) + i.
template <class Height>
dr::TriangleMesh make_grid(uint32_t n, Height&& height) {
    std::vector<glm::vec3> v;
    std::vector<glm::uvec3> f;
    for (uint32_t j = 0; j <= n; ++j)
        for (uint32_t i = 0; i <= n; ++i) {
            const float x = float(i) / float(n), y = float(j) / float(n);
            v.push_back({x, y, height(x, y)});
        }
    for (uint32_t j = 0; j < n; ++j)
        for (uint32_t i = 0; i < n; ++i) {
            const uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 2, d = a + n + 1;
            f.push_back({a, b, c});
            f.push_back({a, c, d});
        }
    return from_arrays(std::move(v), std::move(f));
}

inline glm::vec3 random_unit(std::mt19937& rng) {
    std::normal_distribution<float> g(0.f, 1.f);
    for (;;) {
        const glm::vec3 d(g(rng), g(rng), g(rng));
        const float l = glm::length(d);
        if (l > 1e-3f) return d / l;
    }
}

// How many points differ from the reference in any bit.
inline size_t bit_differences(const std::vector<glm::vec3>& a, const std::vector<glm::vec3>& b) {
    if (a.size() != b.size()) return std::max(a.size(), b.size());
    size_t n = 0;
    for (size_t i = 0; i < a.size(); ++i) n += std::memcmp(&a[i], &b[i], sizeof(glm::vec3)) != 0;
    return n;
}

// The largest coordinate difference between two point lists of one size.
inline float max_error(const std::vector<glm::vec3>& a, const std::vector<glm::vec3>& b) {
    REQUIRE(a.size() == b.size());
    float e = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        const glm::vec3 d = glm::abs(a[i] - b[i]);
        e = std::max({e, d.x, d.y, d.z});
    }
    return e;
}

}  // namespace drtest
