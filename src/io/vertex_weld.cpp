#include "io/vertex_weld.h"

#include <algorithm>
#include <numeric>

namespace dr {

namespace {

// Each vertex's welded index: vertices with equal rows share one, numbered in order of first use.
std::vector<uint32_t> weld_map(size_t count, size_t stride, const std::vector<float>& rows,
                               uint32_t& welded) {
    std::vector<uint32_t> order(count);
    std::iota(order.begin(), order.end(), 0u);
    const auto row = [&](uint32_t i) { return rows.begin() + ptrdiff_t(i * stride); };
    std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
        const auto c = std::lexicographical_compare_three_way(row(a), row(a) + ptrdiff_t(stride),
                                                              row(b), row(b) + ptrdiff_t(stride));
        return c != 0 ? c < 0 : a < b;
    });
    std::vector<uint32_t> rep(count);
    for (size_t k = 0; k < count; ++k) {
        const bool same = k > 0 && std::equal(row(order[k]), row(order[k]) + ptrdiff_t(stride),
                                              row(order[k - 1]));
        rep[order[k]] = same ? rep[order[k - 1]] : order[k];
    }
    std::vector<uint32_t> id(count);
    welded = 0;
    for (size_t i = 0; i < count; ++i) id[i] = rep[i] == i ? welded++ : id[rep[i]];
    return id;
}

template <class T>
std::vector<T> compact(const std::vector<T>& values, const std::vector<uint32_t>& id, uint32_t n) {
    std::vector<T> out(n);
    for (size_t i = id.size(); i-- > 0;) out[id[i]] = values[i];  // every member holds the same
    return out;
}

}  // namespace

void weld_vertices(TriangleMesh& mesh, std::vector<anim::VertexWeights>& weights,
                   std::vector<std::vector<glm::vec3>>* shapes) {
    const size_t n = mesh.rest.size();
    const size_t frames = shapes ? shapes->size() : 1;
    const size_t stride = 3 * frames + (weights.empty() ? 0 : 8);
    std::vector<float> rows;
    rows.reserve(n * stride);
    for (size_t i = 0; i < n; ++i) {
        for (size_t f = 0; f < frames; ++f) {
            const glm::vec3& p = shapes ? (*shapes)[f][i] : mesh.rest[i];
            rows.insert(rows.end(), {p.x, p.y, p.z});
        }
        if (weights.empty()) continue;
        const anim::VertexWeights& w = weights[i];
        for (int k = 0; k < 4; ++k) rows.push_back(float(w.joint[k]));  // exact below 2^24 joints
        for (int k = 0; k < 4; ++k) rows.push_back(w.weight[k]);
    }
    uint32_t count = 0;
    const std::vector<uint32_t> id = weld_map(n, stride, rows, count);
    mesh.rest = compact(mesh.rest, id, count);
    if (!weights.empty()) weights = compact(weights, id, count);
    if (shapes)
        for (auto& s : *shapes) s = compact(s, id, count);
    for (glm::uvec3& t : mesh.indices) t = glm::uvec3(id[t.x], id[t.y], id[t.z]);
}

}  // namespace dr
