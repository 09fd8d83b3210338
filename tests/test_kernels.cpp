// Inside the trace kernels, in every instruction set the CPU runs (kernel_probes.h): what no
// answer shows, since the scalar tests decide every hit. The packet filter drops exactly the lanes
// the scalar test would reject and no fewer; the node test marks exactly the slots entered ahead;
// any hit's walk hands every leaf the same count and mark in every set; a packet's frustum admits
// every slot one of its rays enters.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <vector>

#include "kernel_probes.h"
#include "trace_support.h"

using namespace dr;
using namespace tracetest;

namespace {

// The probes of every instruction set this CPU runs.
std::vector<const drtest::KernelProbes*> runnable_probes() {
    std::vector<const drtest::KernelProbes*> out;
    for (const drtest::KernelProbes* p :
         {&drtest::kSse2Probes, &drtest::kAvx2Probes, &drtest::kAvx512Probes})
        if (cpu_supports(p->isa)) out.push_back(p);
    return out;
}

}  // namespace

TEST_CASE("a packet's frustum test admits every slot that one of its rays enters", "[kernels]") {
    for (const drtest::KernelProbes* probe : runnable_probes()) {
        if (!probe->frustum_slots) continue;
        INFO(to_string(probe->isa));
        std::mt19937 rng(17);
        std::uniform_real_distribution<float> unit(0.f, 1.f);
        MeshTraceTree tree;  // only its root box matters: how far apart origins may lie
        tree.wide.root_box = Aabb{glm::vec3(-100), glm::vec3(100)};
        size_t entered = 0, missed_by_frustum = 0, packets = 0, unused = 0, unused_admitted = 0;
        for (int k = 0; k < 3000; ++k) {
            Ray rays[kRaysPerPacket];
            const glm::vec3 base =
                glm::normalize(glm::vec3(unit(rng) + 0.1f, unit(rng) + 0.1f, -(unit(rng) + 0.1f)));
            const glm::vec3 eye(unit(rng), unit(rng), unit(rng));
            const float spread = k % 2 ? 0.f : 0.5f * unit(rng);
            for (Ray& r : rays) {
                r.origin = eye + spread * glm::vec3(unit(rng), unit(rng), unit(rng));
                r.dir = glm::normalize(base + 0.2f * glm::vec3(unit(rng), unit(rng), -unit(rng)));
                r.tmin = k % 3 == 0 ? 0.5f * unit(rng) : 0.f;
                r.tmax =
                    k % 5 == 0 ? 2.f + 5.f * unit(rng) : std::numeric_limits<float>::infinity();
            }
            WideNode node;
            Node boxes[kWidth];
            for (int s = 0; s < kWidth; ++s) {
                const Ray& r = rays[rng() % kRaysPerPacket];
                const glm::vec3 q = r.origin + (0.1f + 6.f * unit(rng)) * r.dir;
                const glm::vec3 size(unit(rng), unit(rng), unit(rng));
                Aabb box;
                switch (s % 4) {
                    case 0:
                        box = {q, q + size};
                        break;  // a corner on the ray
                    case 1:
                        box = {q - size, q};
                        break;  // the opposite corner
                    case 2:
                        box = {q - size * glm::vec3(1, 0, 1), q + size * glm::vec3(0, 1, 0)};
                        break;
                    default:
                        box = {q - 0.01f * size, q + 0.01f * size};
                        break;  // a small box around
                }
                set_slot_box(node, s, box);
                node.first[s] = 1;
                node.count[s] = 1;
                boxes[s] = Node{box.min, 0, box.max, 1};
            }
            const int in_use = k % 4 == 0 ? 1 + int(rng() % (kWidth - 1)) : kWidth;
            for (int s = in_use; s < kWidth; ++s) {
                set_slot_box(node, s, Aabb{});
                node.first[s] = node.count[s] = 0;
                boxes[s] = Node{Aabb{}.min, 0, Aabb{}.max, 0};
            }
            int frustum;
            if (!probe->frustum_slots(tree, rays, node, &frustum)) continue;
            ++packets;
            unused += size_t(kWidth - in_use);
            unused_admitted += size_t(__builtin_popcount(unsigned(frustum) >> in_use));
            for (int s = 0; s < kWidth; ++s)
                for (const Ray& r : rays) {
                    float entry;
                    if (!slab_test(boxes[s], BoxRay(r), r.tmax, entry)) continue;
                    ++entered;
                    missed_by_frustum += !(frustum >> s & 1);
                }
        }
        CHECK(packets > 2000);
        CHECK(entered > 10000);
        CHECK(missed_by_frustum == 0);
        CHECK(unused > 1000);
        CHECK(unused_admitted == 0);
    }
}

// Any hit's walk tells the leaf test which leaves the ray enters beyond tmin, so that it skips the
// part of the packet test for triangles behind the origin there. Every instruction set's node
// test must enter exactly the slots the scalar slab test enters, and mark as ahead exactly those
// whose entry lies beyond tmin.
TEST_CASE(
    "a node's slot test enters and marks ahead what the scalar slab test does, in every "
    "instruction set",
    "[kernels]") {
    std::mt19937 rng(23);
    std::uniform_real_distribution<float> unit(0.f, 1.f);
    size_t ahead = 0, around = 0, wrong = 0;
    for (int k = 0; k < 2000; ++k) {
        Ray r;
        r.origin = glm::vec3(unit(rng), unit(rng), unit(rng));
        r.dir = drtest::random_unit(rng);
        r.tmin = k % 3 == 0 ? 0.3f * unit(rng) : 0.f;
        const BoxRay br(r);
        WideNode node;
        Node boxes[kWidth];
        for (int s = 0; s < kWidth; ++s) {
            // Boxes around the origin, ahead along the ray, and behind it.
            const float along = s % 3 == 0 ? 0.f : (s % 3 == 1 ? 2.f : -2.f) * unit(rng);
            const glm::vec3 c = r.origin + along * r.dir;
            const glm::vec3 half = 0.05f + 0.5f * glm::vec3(unit(rng), unit(rng), unit(rng));
            const Aabb box{c - half, c + half};
            set_slot_box(node, s, box);
            node.first[s] = 0;
            node.count[s] = uint32_t(s % 2);  // leaves and nodes
            boxes[s] = Node{box.min, 0, box.max, 1};
        }
        for (const drtest::KernelProbes* probe : runnable_probes()) {
            int marks = 0;
            const int hit = probe->node_slots(node, r, &marks);
            for (int s = 0; s < kWidth; ++s) {
                float entry;
                const bool enters = slab_test(boxes[s], br, r.tmax, entry);
                wrong += enters != bool(hit >> s & 1);
                if (!enters) continue;
                const bool beyond = entry > r.tmin;
                (beyond ? ahead : around) += 1;
                wrong += beyond != bool(marks >> s & 1);
            }
        }
    }
    CHECK(ahead > 2000);
    CHECK(around > 2000);
    CHECK(wrong == 0);
}

// Any hit's walk hands the leaf test the same leaves in the same order, each with the same mark,
// in every instruction set: the AVX-512 walk pushes a node's slots by a compressed store, the
// others one by one, and a wrong order or mark there changes no answer (the mark only lets the
// packet test skip work), so only this test sees it. The marks must also be those of the scalar
// slab test on the leaf's box: entered beyond tmin.
TEST_CASE(
    "any hit's walk visits the same leaves, in the same order and marks, in every "
    "instruction set",
    "[kernels]") {
    const TriangleMesh mesh = make_triangle_soup(4000, 0.06f, 7);
    const MeshTraceTree tree = make_trace_tree(build_bvh(mesh), mesh);
    std::vector<Node> leaf_box(mesh.triangle_count() + 1);
    for (const WideNode& n : tree.wide.nodes)
        for (int s = 0; s < kWidth; ++s)
            if (n.count[s] > 0)
                leaf_box.at(n.first[s]) = Node{{n.lo[0][s], n.lo[1][s], n.lo[2][s]},
                                               0,
                                               {n.hi[0][s], n.hi[1][s], n.hi[2][s]},
                                               n.count[s]};
    std::vector<Ray> rays = sun_rays(mesh, 40);
    for (size_t i = 0; i < rays.size(); i += 3) rays[i].tmin = 0.05f;
    using Visits = std::vector<drtest::LeafVisit>;
    auto visits = [&](const drtest::KernelProbes& probe, const Ray& ray) {
        Visits seen(64);
        int n = probe.any_hit_leaves(tree, ray, seen.data(), int(seen.size()));
        if (n > int(seen.size())) {
            seen.resize(size_t(n));
            n = probe.any_hit_leaves(tree, ray, seen.data(), n);
        }
        seen.resize(size_t(n));
        return seen;
    };
    std::vector<Visits> first_isa;
    size_t isas = 0, leaves = 0, marked = 0, wrong_mark = 0, differ = 0;
    for (const drtest::KernelProbes* probe : runnable_probes()) {
        ++isas;
        for (size_t i = 0; i < rays.size(); ++i) {
            const Visits seen = visits(*probe, rays[i]);
            const BoxRay br(rays[i]);
            for (const drtest::LeafVisit& leaf : seen) {
                float entry;
                const Node& box = leaf_box.at(leaf.first);
                const bool enters = slab_test(box, br, rays[i].tmax, entry);
                const bool ahead = enters && entry > rays[i].tmin;
                wrong_mark += !enters || leaf.count != box.count || leaf.entered_ahead != ahead;
                marked += ahead;
            }
            leaves += seen.size();
            if (isas == 1)
                first_isa.push_back(seen);
            else
                differ += seen != first_isa[i];
        }
    }
    INFO(isas << " instruction sets, " << leaves << " leaf visits, " << marked << " marked");
    CHECK(wrong_mark == 0);
    CHECK(differ == 0);
    // Leaves entered ahead and leaves around the origin, thousands of each.
    CHECK(marked > 5000);
    CHECK(leaves - marked > 2000);
}

namespace {

// The scalar watertight test's three float edge functions (Woop, Benthin and Wald: the triangle
// sheared into the ray's frame), re-derived here as the oracle of the packet filter.
std::array<float, 3> edge_functions(const ShearedRay& r, const glm::vec3& p0, const glm::vec3& p1,
                                    const glm::vec3& p2) {
    auto sheared = [&](const glm::vec3& p) {
        const glm::vec3 d = p - r.origin;
        return glm::vec2(d[r.kx] - r.sx * d[r.kz], d[r.ky] - r.sy * d[r.kz]);
    };
    const glm::vec2 a = sheared(p0), b = sheared(p1), c = sheared(p2);
    return {c.x * b.y - c.y * b.x, a.x * c.y - a.y * c.x, b.x * a.y - b.y * a.x};
}

// Whether all three are non-zero and of mixed sign: the only lanes the packet filter may drop for
// PacketFilter::line, and the ones it must drop.
bool line_misses(const std::array<float, 3>& e) {
    const bool none_zero = e[0] != 0.f && e[1] != 0.f && e[2] != 0.f;
    const bool any_neg = e[0] < 0.f || e[1] < 0.f || e[2] < 0.f;
    return none_zero && any_neg && (e[0] > 0.f || e[1] > 0.f || e[2] > 0.f);
}

// Whether one is exactly zero and the other two of opposite signs: the line meets an edge's
// extension outside the triangle, which the filter must keep (the scalar test decides it in
// double).
bool zero_and_mixed(const std::array<float, 3>& e) {
    for (int k = 0; k < 3; ++k)
        if (e[k] == 0.f && e[(k + 1) % 3] * e[(k + 2) % 3] < 0.f) return true;
    return false;
}

// The lanes of 16 triangles that the packet test keeps (with `behind`, the filter's part for
// triangles behind the origin too), at every width the CPU runs, or -1 when the widths disagree.
int kept_at_every_width(const TrianglePacket (&packets)[2], const ShearedRay& sr, bool behind) {
    int kept = -1;
    for (const drtest::KernelProbes* probe : runnable_probes()) {
        const int now = probe->kept_lanes(packets, 16, sr, behind);
        if (kept >= 0 && now != kept) return -1;
        kept = now;
    }
    return kept;
}

// Whether every width keeps `expect` of a leaf of `count` triangles.
bool every_width_keeps(const TrianglePacket (&packets)[2], uint32_t count, const ShearedRay& sr,
                       int expect) {
    for (const drtest::KernelProbes* probe : runnable_probes())
        if (probe->kept_lanes(packets, count, sr, false) != expect) return false;
    return true;
}

}  // namespace

// The packet test at every width drops exactly the lanes the oracle names, no fewer: a filter
// that kept more would still give every right answer (the scalar test decides what it keeps), so
// only this test sees it. Triangles on an integer grid met by rays along the axes through grid
// and half-grid points make edge functions of exactly zero, beside random ones.
TEST_CASE("the packet filter drops exactly the lanes whose line misses, at every width",
          "[kernels]") {
    std::mt19937 rng(23);
    std::uniform_int_distribution<int> grid(0, 3);
    std::uniform_real_distribution<float> u11(-1.f, 1.f);
    size_t wrong = 0, dropped = 0, kept = 0, zero_mixed = 0;
    for (int round = 0; round < 400; ++round) {
        const bool on_grid = round % 2 == 0;
        glm::vec3 v[16][3];
        TrianglePacket packets[2] = {};
        for (int t = 0; t < 16; ++t) {
            for (glm::vec3& p : v[t])
                p = on_grid ? glm::vec3(float(grid(rng)), float(grid(rng)), float(grid(rng) % 2))
                            : glm::vec3(u11(rng), u11(rng), u11(rng));
            packets[t / kPacketLanes].set(t % kPacketLanes, uint32_t(t), v[t][0], v[t][1], v[t][2]);
        }
        for (int k = 0; k < 24; ++k) {
            Ray ray;
            if (on_grid) {
                const float x = 0.5f * float(k % 8) - 0.5f, y = 0.5f * float(k / 3) - 0.5f;
                ray.origin = k % 2 ? glm::vec3(x, y, 3.f) : glm::vec3(x, y, -3.f);
                ray.dir = {0.f, 0.f, k % 2 ? -1.f : 1.f};
            } else {
                ray.origin = 3.f * glm::vec3(u11(rng), u11(rng), u11(rng));
                ray.dir = glm::vec3(u11(rng), u11(rng), u11(rng)) - 0.3f * ray.origin;
            }
            const ShearedRay sr(ray);
            int expect = 0;
            for (int t = 0; t < 16; ++t) {
                const std::array<float, 3> e = edge_functions(sr, v[t][0], v[t][1], v[t][2]);
                expect |= int(!line_misses(e)) << t;
                (line_misses(e) ? dropped : kept) += 1;
                zero_mixed += zero_and_mixed(e);
            }
            wrong += kept_at_every_width(packets, sr, false) != expect;
            // A leaf of five: only its lanes count (AVX-512 reads its one packet twice).
            wrong += !every_width_keeps(packets, 5, sr, expect & 0x1f);
        }
    }
    INFO(dropped << " lanes dropped, " << kept << " kept, " << zero_mixed << " zero and mixed");
    CHECK(wrong == 0);
    CHECK(dropped > 10000);
    CHECK(kept > 10000);
    CHECK(zero_mixed > 500);
}

// PacketFilter::line_and_behind also drops the lanes whose triangle the line crosses behind the
// origin, when the ray starts at tmin >= 0, and keeps every one it crosses ahead. A filter that
// never dropped those would still give every right answer (the scalar test rejects them), so only
// this test sees it. Each triangle is made around the point where the line crosses it, at a known
// distance along the ray, which is the oracle.
TEST_CASE("the packet filter drops the triangles behind the origin, and only those", "[kernels]") {
    std::mt19937 rng(29);
    std::uniform_real_distribution<float> u01(0.f, 1.f), u11(-1.f, 1.f);
    size_t wrong = 0, behind_dropped = 0, ahead_kept = 0, kept_for_negative_tmin = 0;
    for (int round = 0; round < 300; ++round) {
        Ray ray;
        ray.origin = 4.f * glm::vec3(u11(rng), u11(rng), u11(rng));
        ray.dir = glm::vec3(u11(rng), u11(rng), u11(rng)) + glm::vec3(0.f, 0.f, 0.05f);
        float crossing[16];
        TrianglePacket packets[2] = {};
        for (int t = 0; t < 16; ++t) {
            // Distances of 0.05 to 3 ray lengths, behind for even triangles, ahead for odd ones.
            crossing[t] = (t % 2 ? 1.f : -1.f) * (0.05f + 2.95f * u01(rng));
            const glm::vec3 c = ray.origin + crossing[t] * ray.dir;
            glm::vec3 q[3];
            for (glm::vec3& p : q) p = 1.5f * glm::vec3(u11(rng), u11(rng), u11(rng));
            // Shifted so that c is their mean, well inside the triangle.
            const glm::vec3 mean = (q[0] + q[1] + q[2]) / 3.f;
            for (glm::vec3& p : q) p += c - mean;
            packets[t / kPacketLanes].set(t % kPacketLanes, uint32_t(t), q[0], q[1], q[2]);
        }
        // Lanes the line misses by the edge functions (PacketFilter::line's own drop) aside.
        const int line = kept_at_every_width(packets, ShearedRay(ray), false);
        const int behind = kept_at_every_width(packets, ShearedRay(ray), true);
        Ray earlier = ray;
        earlier.tmin = -4.f;  // tmin < 0: a triangle behind the origin may be hit
        const int negative = kept_at_every_width(packets, ShearedRay(earlier), true);
        if (line < 0 || behind < 0 || negative < 0) {
            ++wrong;
            continue;
        }
        for (int t = 0; t < 16; ++t) {
            if (!(line >> t & 1)) continue;  // a thin sliver the line misses
            const bool kept = behind >> t & 1;
            if (crossing[t] < 0.f) {
                wrong += kept;
                behind_dropped += !kept;
            } else {
                wrong += !kept;
                ahead_kept += kept;
            }
            wrong += !(negative >> t & 1);
            kept_for_negative_tmin += negative >> t & 1;
        }
    }
    INFO(behind_dropped << " behind dropped, " << ahead_kept << " ahead kept, "
                        << kept_for_negative_tmin << " kept with tmin < 0");
    CHECK(wrong == 0);
    CHECK(behind_dropped > 1500);
    CHECK(ahead_kept > 1500);
    CHECK(kept_for_negative_tmin > 3000);
}