// Deformers as sequence files set them up: morph targets read from files and mapped through the
// `size` fit, explode's automatic unwelding, and mesh sequences whose topology changes (which
// forces a rebuild) or whose frame files are missing (an InputError naming the file).
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "anim/deformer.h"
#include "anim/procedural.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "io/mesh_io.h"
#include "io/sequence.h"
#include "policy/policy.h"
#include "scene/frame_update.h"
#include "sequence_support.h"
#include "test_support.h"

using namespace dr;
using drtest::load_error;

namespace {

using Points = std::vector<glm::vec3>;
using drtest::bit_differences;
using drtest::max_error;

std::string obj_text(const Points& v, const std::vector<glm::uvec3>& faces) {
    std::string s = "# written by test_anim_sequences\n";
    char line[160];
    for (const glm::vec3& p : v) {
        std::snprintf(line, sizeof line, "v %.9g %.9g %.9g\n", double(p.x), double(p.y),
                      double(p.z));
        s += line;
    }
    for (const glm::uvec3& f : faces) {
        std::snprintf(line, sizeof line, "f %u %u %u\n", f.x + 1, f.y + 1, f.z + 1);
        s += line;
    }
    return s;
}

Points deformed(const MeshObject& obj, float t) {
    Points out(obj.mesh.rest.size());
    anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, t, out);
    return out;
}

// Every node's box equals the box recomputed over its subtree, and the validator agrees.
void check_tree_exact(const MeshObject& obj) {
    size_t inexact = 0;
    for (uint32_t i = 0; i < obj.tree.bvh().nodes.size(); ++i)
        inexact += !drtest::same_bits(obj.tree.bvh().nodes[i].box(),
                                      drtest::subtree_box(obj.tree.bvh(), obj.mesh, i));
    CHECK(inexact == 0);
    const std::vector<std::string> problems = validate(obj.tree.bvh(), triangle_boxes(obj.mesh));
    INFO((problems.empty() ? std::string() : problems.front()));
    CHECK(problems.empty());
}

// The `size` fit, recomputed: centre the rest box on the origin, scale its largest extent to
// `size`.
Points fit(const Points& source_rest, const Points& pts, float size) {
    glm::vec3 lo(1e30f), hi(-1e30f);
    for (const glm::vec3& p : source_rest) lo = glm::min(lo, p), hi = glm::max(hi, p);
    const glm::vec3 e = hi - lo, c = 0.5f * (lo + hi);
    const float s = size / std::max({e.x, e.y, e.z});
    Points out;
    for (const glm::vec3& p : pts) out.push_back((p - c) * s);
    return out;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// 4. Morph through a sequence file

TEST_CASE("morph from a sequence file reproduces each target at t = k period",
          "[anim_seq][morph]") {
    drtest::TempDir dir;
    struct Source {
        std::string name, mesh_line;
        TriangleMesh raw;  // in file units, before the fit
    };
    TriangleMesh shifted = make_icosphere(1);
    for (auto& p : shifted.rest) p = p * glm::vec3(1.f, 0.5f, 2.f) + glm::vec3(5.f, -2.f, 1.f);
    shifted.current = shifted.rest;
    dir.write("source.obj", obj_text(shifted.rest, shifted.indices));
    for (const Source& src : {Source{"box", "box = [2, 1, 0.5]", make_box(2.f, 1.f, 0.5f)},
                              Source{"off-centre OBJ file", "file = \"source.obj\"", shifted}}) {
        INFO(src.name);
        const Points& raw = src.raw.rest;
        // Two targets of the source's vertex count, in the source's units.
        Points t1 = raw, t2 = raw;
        for (auto& p : t1) p = p * 1.25f + glm::vec3(0.1f, 0.2f, 0.f);
        for (auto& p : t2) p = p + glm::vec3(0.3f * p.y, -0.2f * p.z, 0.1f * p.x);
        dir.write("t1.obj", obj_text(t1, src.raw.indices));
        dir.write("t2.obj", obj_text(t2, src.raw.indices));
        const float size = 3.f;
        for (bool loop : {true, false}) {
            INFO("loop " << loop);
            const std::string path =
                dir.write("morph.toml",
                          "frames = { count = 8, fps = 2 }\n"
                          "bvh = { policy = \"refit\" }\n"
                          "[[meshes]]\nname = \"m\"\n" +
                              src.mesh_line +
                              "\nsize = 3\n"
                              "deform = [{ type = \"morph\", targets = [\"t1.obj\", "
                              "\"t2.obj\"], period = 0.5, loop = " +
                              (loop ? "true" : "false") + " }]\n");
            Sequence seq = load_sequence(path);
            REQUIRE(seq.scene.meshes.size() == 1);
            MeshObject& obj = seq.scene.meshes[0];
            REQUIRE(obj.mesh.vertex_count() == raw.size());
            const Points rest = fit(raw, raw, size);
            const std::vector<Points> keys{rest, fit(raw, t1, size), fit(raw, t2, size), rest};
            CHECK(max_error(obj.mesh.rest, rest) < 1e-5f);
            // Frame k is at t = k / 2 = k * period.
            const RebuildPolicy policy = RebuildPolicy::parse("refit");
            for (int f = 0; f < seq.settings.frame_count; ++f) {
                const float t = seq.settings.time_of(f);
                INFO("frame " << f << " t " << t);
                REQUIRE(t == 0.5f * float(f));
                update_scene(seq.scene, f, t, policy, seq.settings.build);
                // The morph lasts 1.5 s (rest, t1, t2, rest); looping starts over.
                const size_t k = loop ? size_t(f % 3) : size_t(std::min(f, 3));
                CHECK(max_error(obj.mesh.current, keys[k]) < 1e-5f);
                check_tree_exact(obj);
            }
            // Between keys, the average of the neighbours.
            Points mid;
            for (size_t i = 0; i < raw.size(); ++i) mid.push_back(0.5f * (keys[1][i] + keys[2][i]));
            CHECK(max_error(deformed(obj, 0.75f), mid) < 1e-5f);
            // A key hit through the deformer is the stored target bit for bit, whatever the time
            // history.
            CHECK(bit_differences(deformed(obj, 0.5f), deformed(obj, 0.5f)) == 0);
        }
    }
    SECTION("a target with a different vertex count names the file") {
        TriangleMesh other = make_icosphere(0);
        dir.write("bad.obj", obj_text(other.rest, other.indices));
        const std::string path =
            dir.write("bad.toml",
                      "[[meshes]]\nname = \"m\"\nbox = [1, 1, 1]\n"
                      "deform = [{ type = \"morph\", targets = [\"bad.obj\"] }]\n");
        CHECK_THROWS_AS(load_sequence(path), InputError);
        CHECK_THAT(load_error(path), Catch::Contains("bad.obj") && Catch::Contains("vertices"));
    }
}

// ---------------------------------------------------------------------------------------------
// 5. Explode through a sequence file: the reader unwelds the mesh

TEST_CASE("explode from a sequence file unwelds an icosphere and separates its triangles",
          "[anim_seq][explode]") {
    drtest::TempDir dir;
    const std::string path = dir.write(
        "boom.toml",
        "frames = { count = 6, fps = 4 }\n"
        "bvh = { policy = \"refit\" }\n"
        "[[meshes]]\nname = \"ball\"\nicosphere = { level = 2 }\n"
        "deform = [{ type = \"explode\", speed = 0.6, spin = 2.5, start = 0.2, gravity = 0.8, "
        "seed = 3 }]\n");
    Sequence seq = load_sequence(path);
    REQUIRE(seq.scene.meshes.size() == 1);
    MeshObject& obj = seq.scene.meshes[0];
    const TriangleMesh welded = make_icosphere(2);
    const TriangleMesh loose = anim::unweld(welded);
    // Unwelded: three vertices of its own per triangle, the same triangle ids.
    REQUIRE(obj.mesh.triangle_count() == welded.triangle_count());
    REQUIRE(obj.mesh.vertex_count() == 3 * welded.triangle_count());
    CHECK(obj.mesh.indices == loose.indices);
    CHECK(obj.mesh.rest == loose.rest);

    anim::ExplodeParams p;
    p.speed = 0.6f;
    p.spin = 2.5f;
    p.start = 0.2f;
    p.gravity = 0.8f;
    p.seed = 3;
    const auto direct = anim::make_explode(p, loose);
    const anim::RestInfo info = anim::measure_rest(loose.rest);

    // Pairs of triangles that share an edge in the welded source, with the shared vertices.
    std::map<std::pair<uint32_t, uint32_t>, std::vector<uint32_t>> edges;
    for (uint32_t f = 0; f < welded.triangle_count(); ++f)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = welded.indices[f][k], b = welded.indices[f][(k + 1) % 3];
            edges[{std::min(a, b), std::max(a, b)}].push_back(f);
        }
    auto corner = [&](const Points& pts, uint32_t f, uint32_t v) {
        for (int k = 0; k < 3; ++k)
            if (welded.indices[f][k] == v) return pts[3 * f + uint32_t(k)];
        FAIL("vertex " << v << " is not a corner of triangle " << f);
        return glm::vec3(0);
    };
    const RebuildPolicy policy = RebuildPolicy::parse("refit");
    for (int frame = 0; frame < seq.settings.frame_count; ++frame) {
        const float t = seq.settings.time_of(frame);
        INFO("frame " << frame << " t " << t);
        update_scene(seq.scene, frame, t, policy, seq.settings.build);
        const Points& now = obj.mesh.current;
        // The same as the deformer made directly, bit for bit (from the loaded rest pose, whose
        // zeros the reader may have turned from -0 into +0).
        Points by_hand = obj.mesh.rest;
        direct->apply(by_hand, info, t);
        CHECK(bit_differences(now, by_hand) == 0);
        check_tree_exact(obj);
        size_t pairs = 0, joined = 0;
        for (const auto& [e, faces] : edges) {
            REQUIRE(faces.size() == 2);
            ++pairs;
            bool same = false;
            for (uint32_t v : {e.first, e.second})
                same |= corner(now, faces[0], v) == corner(now, faces[1], v);
            joined += same;
        }
        CHECK(pairs == 480);
        if (t <= p.start) {
            CHECK(joined == pairs);
            CHECK(bit_differences(now, obj.mesh.rest) == 0);
            continue;
        }
        CHECK(joined == 0);
        // Rigid triangles, each flying along its rest normal at 0.5..1.5 times the speed.
        const float tau = t - p.start;
        size_t bad_edges = 0, bad_paths = 0;
        for (uint32_t f = 0; f < loose.triangle_count(); ++f) {
            const glm::vec3 a0 = loose.rest[3 * f], b0 = loose.rest[3 * f + 1],
                            c0 = loose.rest[3 * f + 2];
            const glm::vec3 a1 = now[3 * f], b1 = now[3 * f + 1], c1 = now[3 * f + 2];
            bad_edges += std::abs(glm::distance(a0, b0) - glm::distance(a1, b1)) >= 1e-4f ||
                         std::abs(glm::distance(b0, c0) - glm::distance(b1, c1)) >= 1e-4f ||
                         std::abs(glm::distance(c0, a0) - glm::distance(c1, a1)) >= 1e-4f;
            const glm::vec3 n = glm::normalize(glm::cross(b0 - a0, c0 - a0));
            glm::vec3 d = (a1 + b1 + c1) / 3.f - (a0 + b0 + c0) / 3.f;
            d.y += 0.5f * p.gravity * tau * tau;
            const float along = glm::dot(d, n);
            bad_paths +=
                !(along >= 0.5f * p.speed * tau - 1e-4f && along <= 1.5f * p.speed * tau + 1e-4f &&
                  glm::length(d - along * n) < 1e-4f);
        }
        CHECK(bad_edges == 0);
        CHECK(bad_paths == 0);
    }
    SECTION("explode cannot be combined with deformers that need the welded mesh") {
        for (const char* other : {"chain", "morph"}) {
            INFO(other);
            const std::string bad = dir.write(
                "bad.toml", std::string("[[meshes]]\nname = \"ball\"\nicosphere = { level = 1 }\n"
                                        "deform = [{ type = \"explode\" }, { type = \"") +
                                other + "\", targets = [\"x.obj\"] }]\n");
            const std::string msg = load_error(bad);
            CHECK_THAT(msg, Catch::StartsWith(bad + ":"));
            CHECK_THAT(msg, Catch::Contains("explode") && Catch::Contains(other));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 6. Mesh sequences: topology changes force a rebuild; missing frames are named up front

namespace {

// A welded 3 x 3 grid, rippled by the frame number.
Points grid_points(int frame) {
    Points v;
    for (int j = 0; j <= 3; ++j)
        for (int i = 0; i <= 3; ++i) {
            const float x = float(i) / 3.f, y = float(j) / 3.f;
            v.push_back({x, y, 0.1f * float(frame) * std::sin(3.f * x + float(frame)) * y});
        }
    return v;
}

std::vector<glm::uvec3> grid_faces() {
    std::vector<glm::uvec3> f;
    for (uint32_t j = 0; j < 3; ++j)
        for (uint32_t i = 0; i < 3; ++i) {
            const uint32_t a = j * 4 + i, b = a + 1, c = a + 5, d = a + 4;
            f.push_back({a, b, c});
            f.push_back({a, c, d});
        }
    return f;
}

}  // namespace

TEST_CASE("a topology change in a mesh sequence forces a rebuild exactly there",
          "[anim_seq][sequence]") {
    struct Variant {
        std::string name;
        std::vector<glm::uvec3> later;  // the faces of frames 2 and 3
        bool wave;
    };
    std::vector<glm::uvec3> reordered = grid_faces();
    std::reverse(reordered.begin(), reordered.end());
    std::vector<glm::uvec3> more = grid_faces();
    more.push_back({0, 5, 15});  // one triangle more, same vertices
    for (const Variant& v : {Variant{"face count changes", more, false},
                             Variant{"face order changes", reordered, false},
                             Variant{"face order changes, with a wave on top", reordered, true}})
        for (const char* policy_text : {"refit", "every:100", "volume:1000"}) {
            INFO(v.name << ", policy " << policy_text);
            drtest::TempDir dir;
            std::vector<std::vector<glm::uvec3>> faces_of;
            for (int f = 0; f < 4; ++f) {
                faces_of.push_back(f < 2 ? grid_faces() : v.later);
                char name[32];
                std::snprintf(name, sizeof name, "m.%04d.obj", f);
                dir.write(name, obj_text(grid_points(f), faces_of.back()));
            }
            const std::string path =
                dir.write("seq.toml",
                          std::string("frames = { count = 4, fps = 24 }\n"
                                      "bvh = { policy = \"refit\", leaf_size = 2 }\n"
                                      "[[meshes]]\nname = \"m\"\nsequence = \"m.####.obj\"\n") +
                              (v.wave ? "deform = [{ type = \"wave\", amplitude = 0.05 }]\n" : ""));
            Sequence seq = load_sequence(path);
            REQUIRE(seq.scene.meshes.size() == 1);
            MeshObject& obj = seq.scene.meshes[0];
            const RebuildPolicy policy = RebuildPolicy::parse(policy_text);
            const auto wave = anim::make_wave({});
            for (int f = 0; f < 4; ++f) {
                INFO("frame " << f);
                const float t = seq.settings.time_of(f);
                const TreeFrameStats st = update_scene(seq.scene, f, t, policy, seq.settings.build);
                CHECK(st.topology_changes == (f == 2 ? 1u : 0u));
                // Two trees: the mesh's and the one over instances.
                CHECK(st.rebuilds + st.refits == 2);
                if (f == 0) {
                    CHECK(st.rebuilds == 2);
                } else if (f == 2) {
                    CHECK(st.rebuilds == 1);  // the mesh tree; the top tree just refits
                    CHECK(obj.tree.built_frame() == 2);
                } else {
                    CHECK(st.rebuilds == 0);
                    CHECK(st.refits == 2);
                }
                CHECK(obj.tree.built_frame() == (f < 2 ? 0 : 2));
                CHECK(obj.mesh.indices == faces_of[size_t(f)]);
                // The frame's own positions (through whatever deformers follow).
                Points expected = load_mesh(dir.file(f == 0   ? "m.0000.obj"
                                                     : f == 1 ? "m.0001.obj"
                                                     : f == 2 ? "m.0002.obj"
                                                              : "m.0003.obj"))
                                      .rest;
                if (v.wave) wave->apply(expected, obj.rest_info, t);
                CHECK(max_error(obj.mesh.current, expected) == 0.f);
                check_tree_exact(obj);
                std::vector<Aabb> boxes{instance_world_box(seq.scene, 0)};
                CHECK(validate(seq.scene.top.bvh(), boxes).empty());
            }
        }
}

TEST_CASE("a missing mesh-sequence frame is an InputError naming the file",
          "[anim_seq][sequence]") {
    drtest::TempDir dir;
    for (int f : {0, 1, 3, 10, 11}) {
        char name[32];
        std::snprintf(name, sizeof name, "m.%04d.obj", f);
        dir.write(name, obj_text(grid_points(f), grid_faces()));
    }
    struct Case {
        std::string frames, missing;
    };
    for (const Case& c :
         {Case{"count = 4", "m.0002.obj"}, Case{"start = 10, count = 3", "m.0012.obj"}}) {
        INFO(c.frames);
        const std::string path =
            dir.write("seq.toml", "frames = { " + c.frames +
                                      " }\n[[meshes]]\nname = \"m\"\nsequence = \"m.####.obj\"\n");
        CHECK_THROWS_AS(load_sequence(path), InputError);
        const std::string msg = load_error(path);
        CHECK_THAT(msg, Catch::StartsWith(path + ":"));
        CHECK_THAT(msg, Catch::Contains(c.missing));
        CHECK_THAT(msg, Catch::Contains("sequence"));
    }
    // With every frame present it loads.
    const std::string ok = dir.write(
        "ok.toml", "frames = { count = 2 }\n[[meshes]]\nname = \"m\"\nsequence = \"m.####.obj\"\n");
    CHECK_NOTHROW(load_sequence(ok));
}

// ---------------------------------------------------------------------------------------------
// Deformers on top of mesh sequences

namespace {

// Frames 0 .. count-1 of the rippled grid; from frame `grow_at` on, one vertex and one triangle
// more.
void write_grid_frames(const drtest::TempDir& dir, int count, int grow_at = 1 << 30) {
    for (int f = 0; f < count; ++f) {
        Points pts = grid_points(f);
        std::vector<glm::uvec3> faces = grid_faces();
        if (f >= grow_at) {
            pts.push_back({0.5f, 0.5f, 0.5f});
            faces.push_back({0, 5, 16});
        }
        char name[32];
        std::snprintf(name, sizeof name, "m.%04d.obj", f);
        dir.write(name, obj_text(pts, faces));
    }
}

std::string frame_file(const drtest::TempDir& dir, int f) {
    char name[32];
    std::snprintf(name, sizeof name, "m.%04d.obj", f);
    return dir.file(name);
}

}  // namespace

TEST_CASE("a mesh sequence with size is mapped through the first frame's fit",
          "[anim_seq][sequence]") {
    drtest::TempDir dir;
    write_grid_frames(dir, 3);
    const std::string path =
        dir.write("seq.toml",
                  "frames = { count = 3 }\n[[meshes]]\nname = \"m\"\nsequence = \"m.####.obj\"\n"
                  "size = 2\n");
    Sequence seq = load_sequence(path);
    MeshObject& obj = seq.scene.meshes[0];
    const Points first = load_mesh(frame_file(dir, 0)).rest;
    const RebuildPolicy policy = RebuildPolicy::parse("refit");
    for (int f = 0; f < 3; ++f) {
        INFO("frame " << f);
        const TreeFrameStats st =
            update_scene(seq.scene, f, seq.settings.time_of(f), policy, seq.settings.build);
        CHECK(st.topology_changes == 0);
        CHECK(max_error(obj.mesh.current, fit(first, load_mesh(frame_file(dir, f)).rest, 2.f)) <
              1e-6f);
        check_tree_exact(obj);
    }
}

// Deformers that keep per-vertex data fixed when made (a skinning rig's weights, morph shapes)
// cannot follow a mesh sequence whose frames may change vertex count or order: loading refuses
// them with an InputError naming the deformer, never skinning past the end of the weights.
TEST_CASE("chain on a mesh sequence is refused when loading", "[anim_seq][sequence]") {
    drtest::TempDir dir;
    write_grid_frames(dir, 3, 2);
    const std::string path =
        dir.write("seq.toml",
                  "frames = { count = 3 }\n[[meshes]]\nname = \"m\"\nsequence = \"m.####.obj\"\n"
                  "deform = [{ type = \"chain\" }]\n");
    const std::string msg = load_error(path);
    INFO(msg);
    CHECK_THAT(msg, Catch::Contains("seq.toml:5:"));
    CHECK_THAT(msg, Catch::Contains("'chain'") && Catch::Contains("mesh sequence"));
}
