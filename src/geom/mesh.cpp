#include "geom/mesh.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <random>

namespace dr {

Aabb TriangleMesh::bounds() const {
    Aabb box;
    for (const glm::uvec3& t : indices)
        box.grow(triangle_box(current[t.x], current[t.y], current[t.z]));
    return box;
}

void check_mesh(const TriangleMesh& mesh, const std::string& source) {
    if (mesh.indices.empty()) throw InputError(source + ": the mesh has no faces");
    const size_t n = mesh.rest.size();
    for (size_t v = 0; v < n; ++v) {
        const glm::vec3& p = mesh.rest[v];
        if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
            throw InputError(source + ": vertex " + std::to_string(v) +
                             " has a non-finite coordinate");
    }
    for (size_t f = 0; f < mesh.indices.size(); ++f) {
        const glm::uvec3& t = mesh.indices[f];
        if (t.x >= n || t.y >= n || t.z >= n)
            throw InputError(source + ": triangle " + std::to_string(f) +
                             " refers to a vertex index out of range (the mesh has " +
                             std::to_string(n) + " vertices)");
    }
}

static TriangleMesh from_rest(std::vector<glm::vec3> rest, std::vector<glm::uvec3> indices) {
    TriangleMesh m;
    m.rest = std::move(rest);
    m.current = m.rest;
    m.indices = std::move(indices);
    return m;
}

TriangleMesh make_box(float sx, float sy, float sz) {
    const glm::vec3 h(0.5f * sx, 0.5f * sy, 0.5f * sz);
    std::vector<glm::vec3> v;
    for (int i = 0; i < 8; ++i)
        v.push_back({(i & 1) ? h.x : -h.x, (i & 2) ? h.y : -h.y, (i & 4) ? h.z : -h.z});
    // Quads as corner bit patterns, counter-clockwise seen from outside.
    const int quads[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4},
                             {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
    std::vector<glm::uvec3> idx;
    for (const auto& q : quads) {
        idx.push_back(glm::uvec3(q[0], q[1], q[2]));
        idx.push_back(glm::uvec3(q[0], q[2], q[3]));
    }
    return from_rest(std::move(v), std::move(idx));
}

TriangleMesh make_icosphere(int level) {
    const float g = (1.f + std::sqrt(5.f)) / 2.f;
    std::vector<glm::vec3> v = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0},
                                {0, -1, g}, {0, 1, g}, {0, -1, -g}, {0, 1, -g},
                                {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
    for (auto& p : v) p = glm::normalize(p);
    std::vector<glm::uvec3> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                 {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                 {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                 {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
    for (int l = 0; l < level; ++l) {
        std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
        auto midpoint = [&](uint32_t a, uint32_t b) {
            auto key = std::minmax(a, b);
            auto [it, fresh] = mid.try_emplace(key, uint32_t(v.size()));
            if (fresh) v.push_back(glm::normalize(v[a] + v[b]));
            return it->second;
        };
        std::vector<glm::uvec3> next;
        next.reserve(f.size() * 4);
        for (const auto& t : f) {
            uint32_t a = midpoint(t.x, t.y), b = midpoint(t.y, t.z), c = midpoint(t.z, t.x);
            next.push_back({t.x, a, c});
            next.push_back({t.y, b, a});
            next.push_back({t.z, c, b});
            next.push_back({a, b, c});
        }
        f.swap(next);
    }
    return from_rest(std::move(v), std::move(f));
}

TriangleMesh make_torus(float major_radius, float minor_radius, uint32_t nu, uint32_t nv) {
    nu = std::max(nu, 2u);
    nv = std::max(nv, 2u);
    const float tau = 2.f * std::numbers::pi_v<float>;
    std::vector<glm::vec3> v;
    v.reserve(size_t(nu) * nv);
    for (uint32_t i = 0; i < nu; ++i) {
        const float a = tau * float(i) / float(nu);
        for (uint32_t j = 0; j < nv; ++j) {
            const float b = tau * float(j) / float(nv);
            const float r = major_radius + minor_radius * std::cos(b);
            v.push_back({r * std::cos(a), minor_radius * std::sin(b), r * std::sin(a)});
        }
    }
    std::vector<glm::uvec3> f;
    f.reserve(size_t(nu) * nv * 2);
    for (uint32_t i = 0; i < nu; ++i) {
        for (uint32_t j = 0; j < nv; ++j) {
            const uint32_t i1 = (i + 1) % nu, j1 = (j + 1) % nv;
            const uint32_t a = i * nv + j, b = i1 * nv + j, c = i1 * nv + j1, d = i * nv + j1;
            f.push_back({a, d, c});
            f.push_back({a, c, b});
        }
    }
    return from_rest(std::move(v), std::move(f));
}

TriangleMesh make_plane(float sx, float sy, uint32_t nu, uint32_t nv) {
    nu = std::max(nu, 1u);
    nv = std::max(nv, 1u);
    std::vector<glm::vec3> v;
    v.reserve(size_t(nu + 1) * (nv + 1));
    for (uint32_t j = 0; j <= nv; ++j)
        for (uint32_t i = 0; i <= nu; ++i)
            v.push_back(
                {sx * (float(i) / float(nu) - 0.5f), sy * (float(j) / float(nv) - 0.5f), 0.f});
    std::vector<glm::uvec3> f;
    f.reserve(size_t(nu) * nv * 2);
    for (uint32_t j = 0; j < nv; ++j)
        for (uint32_t i = 0; i < nu; ++i) {
            const uint32_t a = j * (nu + 1) + i, b = a + 1, c = a + nu + 2, d = a + nu + 1;
            f.push_back({a, b, c});
            f.push_back({a, c, d});
        }
    return from_rest(std::move(v), std::move(f));
}

TriangleMesh make_triangle_soup(uint32_t count, float size, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> unit(0.f, 1.f), offset(-size, size);
    std::vector<glm::vec3> v;
    std::vector<glm::uvec3> f;
    v.reserve(size_t(count) * 3);
    f.reserve(count);
    for (uint32_t i = 0; i < count; ++i) {
        const glm::vec3 c(unit(rng), unit(rng), unit(rng));
        for (int k = 0; k < 3; ++k)
            v.push_back(c + glm::vec3(offset(rng), offset(rng), offset(rng)));
        f.push_back({3 * i, 3 * i + 1, 3 * i + 2});
    }
    return from_rest(std::move(v), std::move(f));
}

}  // namespace dr
