// Shape keys: weights interpolated as keyed, positions = base + sum of weighted target offsets,
// checked against files' own targets and keys (read straight from Assimp's arrays and
// interpolated here) and against small glTF files written here with hand-computed poses.
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <assimp/Importer.hpp>
#include <catch2/catch.hpp>
#include <filesystem>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/type_ptr.hpp>

#include "anim/morph.h"
#include "gltf_writer.h"
#include "io/anim_import.h"
#include "test_support.h"

using namespace dr;

namespace {

std::vector<glm::vec3> played(const ImportedAnimation& a, float t, bool loop = true) {
    anim::Playback playback;
    playback.loop = loop;
    const auto d = make_clip_deformer(a, 0, playback);
    std::vector<glm::vec3> p = a.mesh.rest;
    d->apply(p, anim::measure_rest(a.mesh.rest), t);
    return p;
}

glm::mat4 node_global(const aiNode* n) {
    glm::mat4 m(1);
    for (; n; n = n->mParent) m = glm::transpose(glm::make_mat4(&n->mTransformation.a1)) * m;
    return m;
}

// Target a's weight at `ticks`, linearly between the surrounding keys, held at both ends.
float keyed_weight(const aiMeshMorphAnim& ma, unsigned a, double ticks) {
    const auto weight = [&](unsigned k) {
        for (unsigned i = 0; i < ma.mKeys[k].mNumValuesAndWeights; ++i)
            if (ma.mKeys[k].mValues[i] == a) return ma.mKeys[k].mWeights[i];
        return 0.0;
    };
    if (ticks <= ma.mKeys[0].mTime) return float(weight(0));
    for (unsigned k = 0; k + 1 < ma.mNumKeys; ++k) {
        const double t0 = ma.mKeys[k].mTime, t1 = ma.mKeys[k + 1].mTime;
        if (ticks < t1) {
            const double u = (ticks - t0) / (t1 - t0);
            return float(weight(k) + u * (weight(k + 1) - weight(k)));
        }
    }
    return float(weight(ma.mNumKeys - 1));
}

// The file's own pose of its single morphing mesh at `seconds`, per raw vertex.
std::vector<glm::vec3> file_pose(const aiScene& s, double seconds) {
    const aiAnimation& an = *s.mAnimations[0];
    const aiMeshMorphAnim& ma = *an.mMorphMeshChannels[0];
    const aiNode* node = s.mRootNode->FindNode(ma.mName);
    REQUIRE(node);
    REQUIRE(node->mNumMeshes == 1);
    const aiMesh& m = *s.mMeshes[node->mMeshes[0]];
    const glm::mat4 g = node_global(node);
    const double tps = an.mTicksPerSecond > 0 ? an.mTicksPerSecond : 25.0;
    std::vector<glm::vec3> out;
    for (unsigned v = 0; v < m.mNumVertices; ++v) {
        const glm::vec3 base(m.mVertices[v].x, m.mVertices[v].y, m.mVertices[v].z);
        glm::vec3 p = base;
        for (unsigned a = 0; a < m.mNumAnimMeshes; ++a) {
            const aiVector3D& q = m.mAnimMeshes[a]->mVertices[v];  // absolute, as Assimp gives
            p += keyed_weight(ma, a, seconds * tps) * (glm::vec3(q.x, q.y, q.z) - base);
        }
        out.push_back(glm::vec3(g * glm::vec4(p, 1.f)));
    }
    return out;
}

// Every imported triangle (welding keeps triangle order) against the raw face's posed corners.
void check_faces(const aiMesh& m, const std::vector<glm::vec3>& expected,
                 const TriangleMesh& imported, const std::vector<glm::vec3>& got, float tol) {
    REQUIRE(imported.indices.size() == m.mNumFaces);
    for (unsigned f = 0; f < m.mNumFaces; ++f)
        for (int c = 0; c < 3; ++c) {
            const glm::vec3 e = expected[m.mFaces[f].mIndices[c]];
            const glm::vec3 g = got[imported.indices[f][c]];
            INFO("face " << f << " corner " << c);
            REQUIRE(glm::length(e - g) <= tol);
        }
}

// Two targets on a triangle: target 0 lifts corner 0 by (0, 0, 1), target 1 corner 1 by
// (0, 0, 2); keys at 0, 1, 2 s of weights (0, 0), (1, 0), (0.5, 1). The node is moved by
// (3, 0, 0).
// With `moving`, a second channel moves the node from (3, 0, 0) to (3, 0, 4) over 2 s.
std::string write_two_targets(const drtest::TempDir& dir, const std::string& interpolation,
                              bool binary = false, bool moving = false) {
    drtest::GltfWriter w;
    const int pos = w.floats({0, 0, 0, 1, 0, 0, 0, 1, 0}, 3);
    const int t0 = w.floats({0, 0, 1, 0, 0, 0, 0, 0, 0}, 3);
    const int t1 = w.floats({0, 0, 0, 0, 0, 2, 0, 0, 0}, 3);
    const int times = w.floats({0, 1, 2}, 1);
    std::vector<float> weights{0, 0, 1, 0, 0.5f, 1};
    if (interpolation == "CUBICSPLINE") {  // in-tangent, value, out-tangent per key
        std::vector<float> cubic;
        for (int k = 0; k < 3; ++k) {
            cubic.insert(cubic.end(), {0.25f, -0.5f});
            cubic.insert(cubic.end(), {weights[size_t(2 * k)], weights[size_t(2 * k + 1)]});
            cubic.insert(cubic.end(), {0.75f, -1.5f});
        }
        weights = cubic;
    }
    const int out = w.floats(weights, 1);
    const int idx = w.indices({0, 1, 2});
    const int move_t = w.floats({0, 2}, 1);
    const int move_v = w.floats({3, 0, 0, 3, 0, 4}, 3);
    const std::string move_channel =
        moving ? ",{\"sampler\":1,\"target\":{\"node\":0,\"path\":\"translation\"}}" : "";
    const std::string move_sampler = moving ? ",{\"input\":" + std::to_string(move_t) +
                                                  ",\"output\":" + std::to_string(move_v) + "}"
                                            : "";
    const std::string path = dir.file("two-targets-" + interpolation + (moving ? "-moving" : "") +
                                      (binary ? ".glb" : ".gltf"));
    const std::string members =
        "\"scene\":0,\"scenes\":[{\"nodes\":[0]}],"
        "\"nodes\":[{\"mesh\":0,\"name\":\"lift\",\"translation\":[3,0,0]}],"
        "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":" +
        std::to_string(pos) + "},\"indices\":" + std::to_string(idx) +
        ",\"targets\":[{\"POSITION\":" + std::to_string(t0) +
        "},{\"POSITION\":" + std::to_string(t1) +
        "}]}]}],"
        "\"animations\":[{\"name\":\"lift\",\"channels\":[{\"sampler\":0,\"target\":"
        "{\"node\":0,\"path\":\"weights\"}}" +
        move_channel + "],\"samplers\":[{\"input\":" + std::to_string(times) +
        ",\"output\":" + std::to_string(out) + ",\"interpolation\":\"" + interpolation + "\"}" +
        move_sampler + "]}]";
    if (binary)
        w.write_glb(path, members);
    else
        w.write(path, members);
    return path;
}

// Corner positions of the two-target triangle at weights (w0, w1).
std::vector<glm::vec3> two_target_pose(float w0, float w1) {
    const glm::vec3 node(3, 0, 0);
    return {node + glm::vec3(0, 0, 0) + w0 * glm::vec3(0, 0, 1),
            node + glm::vec3(1, 0, 0) + w1 * glm::vec3(0, 0, 2), node + glm::vec3(0, 1, 0)};
}

void check_triangle(const ImportedAnimation& a, const std::vector<glm::vec3>& got,
                    const std::vector<glm::vec3>& expected) {
    REQUIRE(a.mesh.indices.size() == 1);
    for (int c = 0; c < 3; ++c) {
        INFO("corner " << c);
        REQUIRE(glm::length(got[a.mesh.indices[0][c]] - expected[size_t(c)]) <= 1e-5f);
    }
}

anim::Morph one_target_morph(anim::Interpolation interpolation) {
    anim::Morph m;
    m.targets.push_back({{0}, {glm::vec3(0, 1, 0)}});
    m.default_weights = {0.f};
    anim::MorphClip clip;
    clip.duration = 2.f;
    anim::WeightTrack track;
    track.targets = {0};
    track.weights.interpolation = interpolation;
    track.weights.times = {0.f, 2.f};
    track.weights.values = {{0.f}, {1.f}};
    track.weights.in_tangents = {{0.f}, {0.f}};
    track.weights.out_tangents = {{0.f}, {0.f}};
    clip.tracks.push_back(track);
    m.clips.push_back(clip);
    return m;
}

}  // namespace

TEST_CASE("a step weight track holds each key until the next", "[morph]") {
    const anim::Morph m = one_target_morph(anim::Interpolation::step);
    for (float t : {0.f, 0.5f, 1.99f}) CHECK(anim::morph_weights(m, m.clips[0], t)[0] == 0.f);
    CHECK(anim::morph_weights(m, m.clips[0], 2.f)[0] == 1.f);
}

TEST_CASE("a cubic weight track with flat tangents is the smoothstep between its keys", "[morph]") {
    const anim::Morph m = one_target_morph(anim::Interpolation::cubic_spline);
    for (float t : {0.f, 0.3f, 1.f, 1.7f, 2.f}) {
        const float u = t / 2.f;
        CHECK(anim::morph_weights(m, m.clips[0], t)[0] ==
              Approx(3 * u * u - 2 * u * u * u).margin(1e-6));
    }
}

TEST_CASE("a track leaves the targets it does not key at their default weights", "[morph]") {
    anim::Morph m = one_target_morph(anim::Interpolation::linear);
    m.targets.push_back({{1}, {glm::vec3(1, 0, 0)}});
    m.default_weights.push_back(0.25f);
    const std::vector<glm::vec3> rest{glm::vec3(0), glm::vec3(5, 0, 0)};
    std::vector<glm::vec3> out(2);
    anim::apply_morph(m, anim::morph_weights(m, m.clips[0], 1.f), rest, out);
    CHECK(out[0] == glm::vec3(0, 0.5f, 0));
    CHECK(out[1] == glm::vec3(5.25f, 0, 0));
}

TEST_CASE("shape keys come before skinning", "[morph]") {
    auto morph = std::make_shared<anim::Morph>(one_target_morph(anim::Interpolation::linear));
    auto skin = std::make_shared<anim::Skin>();
    anim::Joint j;
    j.name = "root";
    skin->joints.push_back(j);
    anim::Clip clip;
    clip.duration = 2.f;
    anim::Channel ch;
    ch.position_times = {0.f, 2.f};
    ch.positions = {glm::vec3(0), glm::vec3(0, 0, 4)};
    ch.rotation_times = {0.f};
    ch.rotations = {glm::angleAxis(glm::half_pi<float>(), glm::vec3(0, 0, 1))};
    clip.channels.push_back(ch);
    skin->clips.push_back(clip);
    const std::vector<glm::vec3> rest{glm::vec3(1, 0, 0), glm::vec3(2, 0, 0)};
    skin->weights.assign(2, anim::VertexWeights{glm::uvec4(0), glm::vec4(1, 0, 0, 0)});
    anim::Playback playback;
    playback.loop = false;
    const auto d = anim::make_morph_skinning(morph, skin, 0, playback, rest);
    std::vector<glm::vec3> p = rest;
    d->apply(p, anim::measure_rest(rest), 1.f);
    // Vertex 0 is morphed to (1, 0.5, 0), then turned a quarter about z and lifted by 2.
    const glm::mat4 joint = glm::translate(glm::mat4(1), glm::vec3(0, 0, 2)) *
                            glm::rotate(glm::mat4(1), glm::half_pi<float>(), glm::vec3(0, 0, 1));
    CHECK(glm::length(p[0] - glm::vec3(joint * glm::vec4(1, 0.5f, 0, 1))) < 1e-5f);
    CHECK(glm::length(p[1] - glm::vec3(joint * glm::vec4(2, 0, 0, 1))) < 1e-5f);
}

TEST_CASE("a glTF file's linear weight keys play its two targets", "[morph]") {
    drtest::TempDir dir;
    const ImportedAnimation a = import_animation(write_two_targets(dir, "LINEAR"));
    REQUIRE(a.morph);
    REQUIRE(a.clip_names == std::vector<std::string>{"lift"});
    check_triangle(a, a.mesh.rest, two_target_pose(0, 0));
    check_triangle(a, played(a, 0.5f, false), two_target_pose(0.5f, 0));
    check_triangle(a, played(a, 1.f, false), two_target_pose(1, 0));
    check_triangle(a, played(a, 1.5f, false), two_target_pose(0.75f, 0.5f));
    check_triangle(a, played(a, 2.f, false), two_target_pose(0.5f, 1));
    check_triangle(a, played(a, 7.f, false), two_target_pose(0.5f, 1));
}

TEST_CASE("a glTF file's step weight keys hold until the next key", "[morph]") {
    drtest::TempDir dir;
    const bool binary = GENERATE(false, true);
    INFO((binary ? ".glb" : ".gltf"));
    const ImportedAnimation a = import_animation(write_two_targets(dir, "STEP", binary));
    REQUIRE(a.morph);
    check_triangle(a, played(a, 0.5f, false), two_target_pose(0, 0));
    check_triangle(a, played(a, 1.f, false), two_target_pose(1, 0));
    check_triangle(a, played(a, 1.99f, false), two_target_pose(1, 0));
    check_triangle(a, played(a, 2.f, false), two_target_pose(0.5f, 1));
}

// glTF's cubic Hermite between keys k and k + 1, one second apart: the written in-tangents are
// (0.25, -0.5) and out-tangents (0.75, -1.5) at every key.
float hermite_weight(const std::vector<float>& keyed, int target, float t) {
    const int k = std::min(int(t), 1);
    const float s = t - float(k);
    const float in = target == 0 ? 0.25f : -0.5f, out = target == 0 ? 0.75f : -1.5f;
    const float p0 = keyed[size_t(2 * k + target)], p1 = keyed[size_t(2 * k + 2 + target)];
    return (2 * s * s * s - 3 * s * s + 1) * p0 + (s * s * s - 2 * s * s + s) * out +
           (-2 * s * s * s + 3 * s * s) * p1 + (s * s * s - s * s) * in;
}

TEST_CASE("a glTF file's cubic-spline weight keys follow the file's tangents", "[morph]") {
    drtest::TempDir dir;
    const ImportedAnimation a = import_animation(write_two_targets(dir, "CUBICSPLINE"));
    REQUIRE(a.morph);
    const std::vector<float> keyed{0, 0, 1, 0, 0.5f, 1};
    for (float t : {0.f, 0.3f, 0.5f, 1.f, 1.25f, 1.5f, 1.9f, 2.f}) {
        INFO("t = " << t);
        check_triangle(a, played(a, t, false),
                       two_target_pose(hermite_weight(keyed, 0, t), hermite_weight(keyed, 1, t)));
    }
}

TEST_CASE("a glTF file's shape keys and node motion combine, shape keys first", "[morph]") {
    drtest::TempDir dir;
    const ImportedAnimation a = import_animation(write_two_targets(dir, "LINEAR", false, true));
    REQUIRE(a.morph);
    REQUIRE(a.skin);  // the node's motion, played as a rigid joint
    for (float t : {0.f, 0.5f, 1.f, 1.5f, 2.f}) {
        INFO("t = " << t);
        const float w0 = t <= 1.f ? t : 1.f - 0.5f * (t - 1.f), w1 = t <= 1.f ? 0.f : t - 1.f;
        std::vector<glm::vec3> want = two_target_pose(w0, w1);
        for (glm::vec3& p : want) p.z += 2.f * t;
        check_triangle(a, played(a, t, false), want);
    }
}

TEST_CASE("a glTF file with shape keys but no animation has no clip to play", "[morph]") {
    drtest::TempDir dir;
    drtest::GltfWriter w;
    const int pos = w.floats({0, 0, 0, 1, 0, 0, 0, 1, 0}, 3);
    const int t0 = w.floats({0, 0, 1, 0, 0, 0, 0, 0, 0}, 3);
    const std::string path = dir.file("still.gltf");
    w.write(path,
            "\"scene\":0,\"scenes\":[{\"nodes\":[0]}],\"nodes\":[{\"mesh\":0}],"
            "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":" +
                std::to_string(pos) + "},\"targets\":[{\"POSITION\":" + std::to_string(t0) +
                "}]}],\"weights\":[0.5]}]");
    const ImportedAnimation a = import_animation(path);
    REQUIRE(a.morph);
    CHECK(a.clip_names.empty());
    CHECK(a.morph->default_weights == std::vector<float>{0.5f});
}

TEST_CASE("a glTF file whose animation reaches past its buffer is refused in one line", "[morph]") {
    drtest::TempDir dir;
    const std::string path = write_two_targets(dir, "STEP");
    std::string text = drtest::read_text(path);
    // The key times' accessor (index 3) claims more keys than its view holds.
    const std::string key = "\"count\":3,\"type\":\"SCALAR\",\"min\"";
    const size_t at = text.find(key);
    REQUIRE(at != std::string::npos);
    text.replace(at, key.size(), "\"count\":300,\"type\":\"SCALAR\",\"min\"");
    const std::string bad = dir.write("bad.gltf", text);
    try {
        (void)import_animation(bad);
        FAIL("accepted");
    } catch (const InputError& e) {
        const std::string what = e.what();
        CHECK(what.find(bad) != std::string::npos);
        CHECK(what.find('\n') == std::string::npos);
    }
}

TEST_CASE("AnimatedMorphCube plays its file's targets and weights", "[morph]") {
    const std::string path =
        std::string(DEFORMRAY_SOURCE_DIR) + "/assets/anim/AnimatedMorphCube.gltf";
    if (!std::filesystem::exists(path)) {
        WARN("skipped: " << path << " is missing (run tools/get-meshes.sh)");
        return;
    }
    const ImportedAnimation a = import_animation(path);
    REQUIRE(a.morph);
    REQUIRE(a.morph->targets.size() == 2);
    Assimp::Importer importer;
    const aiScene* s = importer.ReadFile(path, aiProcess_Triangulate);
    REQUIRE(s);
    REQUIRE(s->mNumMeshes == 1);
    const float size = glm::length(a.mesh.bounds().max - a.mesh.bounds().min);
    const double duration = s->mAnimations[0]->mDuration / s->mAnimations[0]->mTicksPerSecond;
    for (double t : {0.0, 0.4, 1.0, 1.37, 2.1, 2.9, 3.5, 4.1}) {
        INFO("t = " << t);
        REQUIRE(t < duration);
        check_faces(*s->mMeshes[0], file_pose(*s, t), a.mesh, played(a, float(t)), 1e-5f * size);
    }
}

TEST_CASE("the shipped shape-key scene's shape keys move its sphere", "[morph]") {
    const std::string root = DEFORMRAY_SOURCE_DIR;
    const std::string file = root + "/assets/baked/shapekeys.gltf";
    if (!std::filesystem::exists(file)) {
        WARN("skipped: " << file << " is missing (run tools/bake-assets.sh)");
        return;
    }
    const ImportedAnimation a = import_animation(file);
    REQUIRE(a.morph);
    REQUIRE(a.morph->targets.size() == 4);
    REQUIRE(a.clip_names == std::vector<std::string>{"bounce"});
    // The sphere's lowest point stays on the ground while it touches it (squash and stretch
    // scale about that point), and the node lifts it in between.
    const auto lowest = [&](float t) {
        float y = 1e30f;
        for (const glm::vec3& p : played(a, t)) y = std::min(y, p.y);
        return y;
    };
    CHECK(lowest(0.f) == Approx(0.f).margin(1e-5));
    CHECK(lowest(0.5f) > 0.3f);
}
