// Recorded animation through Assimp: skinned characters (skeleton, weights, clips) and
// per-vertex keyframes (MD2), checked against poses computed here straight from Assimp's own
// key values, and every bad file reported as an InputError naming it.
#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <assimp/Importer.hpp>
#include <catch2/catch.hpp>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "anim/keyframes.h"
#include "anim/skinning.h"
#include "io/anim_import.h"
#include "test_support.h"

using namespace dr;

namespace {

std::string anim_asset(const std::string& name) {
    return std::string(DEFORMRAY_SOURCE_DIR) + "/assets/anim/" + name;
}

#define REQUIRE_ASSET(path)                                                     \
    if (!std::filesystem::exists(path)) {                                       \
        WARN("skipped: " << (path) << " is missing (run tools/get-meshes.sh)"); \
        return;                                                                 \
    }

float diagonal(const TriangleMesh& m) {
    const Aabb b = m.bounds();
    return glm::length(b.max - b.min);
}

std::vector<glm::vec3> skinned(const ImportedAnimation& a, int clip, float t) {
    const auto deformer = anim::make_skinning(a.skin, clip, anim::Playback{}, a.mesh.rest);
    std::vector<glm::vec3> p = a.mesh.rest;
    deformer->apply(p, anim::measure_rest(a.mesh.rest), t);
    return p;
}

std::string read_bytes(const std::string& path) {
    return drtest::read_text(path);
}

int32_t header_i32(const std::string& bytes, size_t at) {
    int32_t v = 0;
    std::memcpy(&v, bytes.data() + at, 4);
    return v;
}

void require_input_error(const std::string& path) {
    INFO("importing " << path);
    try {
        (void)import_animation(path);
        FAIL("no InputError thrown");
    } catch (const InputError& e) {
        INFO("message: " << e.what());
        CHECK_THAT(e.what(), Catch::Contains(path));
    }
}

// ---- The oracle: Assimp's scene, posed by hand from the raw keys of one clip at a time that
// is a key of every animated channel, so no interpolation is involved.

struct Oracle {
    Assimp::Importer importer;
    const aiScene* scene = nullptr;

    explicit Oracle(const std::string& path) {
        // The importer's flags, so that faces come in the same order.
        importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE,
                                    aiPrimitiveType_POINT | aiPrimitiveType_LINE);
        scene =
            importer.ReadFile(path, aiProcess_Triangulate | aiProcess_LimitBoneWeights |
                                        aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
        REQUIRE(scene);
    }

    const aiNodeAnim* channel(const aiAnimation& a, const aiNode* node) const {
        for (unsigned c = 0; c < a.mNumChannels; ++c)
            if (a.mChannels[c]->mNodeName == node->mName) return a.mChannels[c];
        return nullptr;
    }

    template <class Key>
    static decltype(Key::mValue) key_at(const Key* keys, unsigned n, double ticks) {
        if (n == 1) return keys[0].mValue;
        for (unsigned k = 0; k < n; ++k)
            if (keys[k].mTime == ticks) return keys[k].mValue;
        FAIL("no key at tick " << ticks);
        return keys[0].mValue;
    }

    aiMatrix4x4 local(const aiAnimation& a, const aiNode* node, double ticks) const {
        const aiNodeAnim* ch = channel(a, node);
        if (!ch) return node->mTransformation;
        REQUIRE(ch->mNumPositionKeys > 0);
        REQUIRE(ch->mNumRotationKeys > 0);
        REQUIRE(ch->mNumScalingKeys > 0);
        return aiMatrix4x4(key_at(ch->mScalingKeys, ch->mNumScalingKeys, ticks),
                           key_at(ch->mRotationKeys, ch->mNumRotationKeys, ticks),
                           key_at(ch->mPositionKeys, ch->mNumPositionKeys, ticks));
    }

    aiMatrix4x4 global(const aiAnimation& a, const aiNode* node, double ticks) const {
        aiMatrix4x4 m = local(a, node, ticks);
        for (const aiNode* p = node->mParent; p; p = p->mParent) m = local(a, p, ticks) * m;
        return m;
    }

    // Every skinned vertex of the (single) mesh, as weighted sums of bone * offset * v.
    std::vector<aiVector3D> pose(const aiAnimation& a, double ticks) const {
        REQUIRE(scene->mNumMeshes == 1);
        const aiMesh& m = *scene->mMeshes[0];
        std::vector<aiVector3D> sum(m.mNumVertices, aiVector3D(0, 0, 0));
        std::vector<float> total(m.mNumVertices, 0.f);
        for (unsigned b = 0; b < m.mNumBones; ++b) {
            const aiBone& bone = *m.mBones[b];
            const aiNode* node = scene->mRootNode->FindNode(bone.mName);
            REQUIRE(node);
            const aiMatrix4x4 skin = global(a, node, ticks) * bone.mOffsetMatrix;
            for (unsigned w = 0; w < bone.mNumWeights; ++w) {
                const aiVertexWeight& vw = bone.mWeights[w];
                sum[vw.mVertexId] += vw.mWeight * (skin * m.mVertices[vw.mVertexId]);
                total[vw.mVertexId] += vw.mWeight;
            }
        }
        for (unsigned v = 0; v < m.mNumVertices; ++v) {
            REQUIRE(total[v] > 0.f);
            sum[v] /= total[v];
        }
        return sum;
    }
};

// Key ticks shared by every channel that has more than one key, inside the clip.
// A minimal MD3 (Quake 3) file: one surface of the given triangles, one frame per shape;
// coordinates are stored as int16 in 1/64 units.
template <class T>
void put(std::string& out, T v) {
    out.append(reinterpret_cast<const char*>(&v), sizeof v);
}
void put_name(std::string& out, const std::string& name, size_t n) {
    out += name;
    out.append(n - name.size(), '\0');
}
std::string make_md3(const std::vector<std::vector<glm::vec3>>& shapes,
                     const std::vector<glm::ivec3>& tris) {
    const int32_t nf = int32_t(shapes.size()), nv = int32_t(shapes[0].size());
    const int32_t nt = int32_t(tris.size());
    std::string body;  // triangles, one shader, texture coordinates, positions
    for (const glm::ivec3& t : tris) put(body, t.x), put(body, t.y), put(body, t.z);
    const int32_t o_tri = 108, o_shader = o_tri + 12 * nt, o_st = o_shader + 68;
    const int32_t o_xyz = o_st + 8 * nv, o_end = o_xyz + 8 * nv * nf;
    put_name(body, "", 68);
    for (int32_t v = 0; v < nv; ++v) put(body, 0.f), put(body, 0.f);
    for (const auto& shape : shapes)
        for (const glm::vec3& p : shape)
            put(body, int16_t(p.x * 64)), put(body, int16_t(p.y * 64)),
                put(body, int16_t(p.z * 64)), put(body, int16_t(0));
    std::string surface = "IDP3";
    put_name(surface, "surface", 64);
    for (int32_t v : {0, nf, 1, nv, nt, o_tri, o_shader, o_st, o_xyz, o_end}) put(surface, v);
    surface += body;
    std::string frames;
    for (int32_t f = 0; f < nf; ++f) {
        for (float v : {-2.f, -2.f, -2.f, 2.f, 2.f, 2.f, 0.f, 0.f, 0.f, 2.f}) put(frames, v);
        put_name(frames, "frame", 16);
    }
    const int32_t o_frames = 108, o_surfaces = o_frames + int32_t(frames.size());
    std::string file = "IDP3";
    put(file, int32_t(15));
    put_name(file, "test", 64);
    for (int32_t v :
         {0, nf, 0, 1, 0, o_frames, o_surfaces, o_surfaces, o_surfaces + int32_t(surface.size())})
        put(file, v);
    return file + frames + surface;
}

std::vector<double> common_key_ticks(const aiAnimation& a) {
    std::set<double> common;
    bool first = true;
    const auto meet = [&](auto* keys, unsigned n) {
        if (n <= 1) return;
        std::set<double> mine;
        for (unsigned k = 0; k < n; ++k) mine.insert(keys[k].mTime);
        if (first) common = mine;
        std::set<double> both;
        for (double t : common)
            if (mine.count(t)) both.insert(t);
        common = both;
        first = false;
    };
    for (unsigned c = 0; c < a.mNumChannels; ++c) {
        meet(a.mChannels[c]->mPositionKeys, a.mChannels[c]->mNumPositionKeys);
        meet(a.mChannels[c]->mRotationKeys, a.mChannels[c]->mNumRotationKeys);
        meet(a.mChannels[c]->mScalingKeys, a.mChannels[c]->mNumScalingKeys);
    }
    std::vector<double> out;
    for (double t : common)
        if (t > 0 && t < a.mDuration) out.push_back(t);
    return out;
}

}  // namespace

TEST_CASE("animation files are recognised by extension", "[anim_import]") {
    for (const char* p : {"a.x", "a.X", "b.fbx", "c.gltf", "d.GLB", "e.dae", "f.md2", "g.MD3"})
        CHECK(is_animation_file(p));
    for (const char* p : {"a.off", "a.obj", "a", "x", "a.x.off", "md2"})
        CHECK_FALSE(is_animation_file(p));
}

TEST_CASE("Testwuson.X imports a skeleton, normalised weights and clips", "[anim_import]") {
    const std::string path = anim_asset("Testwuson.X");
    REQUIRE_ASSET(path);
    const ImportedAnimation a = import_animation(path);
    REQUIRE(a.skin);
    CHECK_FALSE(a.keyframes);
    const anim::Skin& skin = *a.skin;
    CHECK(skin.joints.size() >= 37);
    CHECK(skin.joints.size() <= 45);  // the 37 bones and a few scene nodes
    for (size_t j = 0; j < skin.joints.size(); ++j) CHECK(skin.joints[j].parent < int(j));
    REQUIRE(skin.clips.size() >= 1);
    REQUIRE(a.clip_names.size() == skin.clips.size());
    for (size_t c = 0; c < skin.clips.size(); ++c) {
        CHECK(a.clip_names[c] == skin.clips[c].name);
        CHECK(skin.clips[c].channels.size() == skin.joints.size());
    }
    CHECK(a.clip_names[0] == "Wuson_Run");  // file order
    CHECK(a.mesh.triangle_count() == 3732);
    CHECK(a.mesh.current == a.mesh.rest);
    CHECK_NOTHROW(check_mesh(a.mesh, path));

    REQUIRE(skin.weights.size() == a.mesh.vertex_count());
    std::set<uint32_t> used;
    for (const anim::VertexWeights& w : skin.weights) {
        CHECK(std::abs(w.weight.x + w.weight.y + w.weight.z + w.weight.w - 1.f) <= 1e-5f);
        for (int k = 0; k < 4; ++k) {
            CHECK(w.weight[k] >= 0.f);
            CHECK(w.joint[k] < skin.joints.size());
            if (w.weight[k] > 0.f) used.insert(w.joint[k]);
        }
    }
    CHECK(used.size() == 37);  // every bone moves some vertex
}

TEST_CASE("skinned playback at a key time matches the pose built from the raw keys",
          "[anim_import]") {
    const std::string path = anim_asset("Testwuson.X");
    REQUIRE_ASSET(path);
    const ImportedAnimation a = import_animation(path);
    REQUIRE(a.skin);
    const Oracle oracle(path);
    const float size = diagonal(a.mesh);
    const aiMesh& mesh = *oracle.scene->mMeshes[0];
    REQUIRE(mesh.mNumFaces == a.mesh.triangle_count());
    int tested = 0;
    for (unsigned c = 0; c < oracle.scene->mNumAnimations; ++c) {
        const aiAnimation& anim = *oracle.scene->mAnimations[c];
        const std::vector<double> ticks = common_key_ticks(anim);
        if (ticks.empty()) continue;
        const double tick = ticks[ticks.size() / 2];
        const double tps = anim.mTicksPerSecond > 0 ? anim.mTicksPerSecond : 25.0;
        INFO("clip " << anim.mName.C_Str() << " at tick " << tick);
        const std::vector<aiVector3D> expected = oracle.pose(anim, tick);
        const std::vector<glm::vec3> got = skinned(a, int(c), float(tick / tps));
        float worst = 0.f, moved = 0.f;
        // Triangles keep Assimp's order, so corners correspond even though vertices are welded.
        for (unsigned f = 0; f < mesh.mNumFaces; ++f)
            for (int k = 0; k < 3; ++k) {
                const aiVector3D& e = expected[mesh.mFaces[f].mIndices[k]];
                const glm::vec3 g = got[a.mesh.indices[f][k]];
                worst = std::max(worst, glm::length(g - glm::vec3(e.x, e.y, e.z)));
                moved = std::max(moved, glm::length(g - a.mesh.rest[a.mesh.indices[f][k]]));
            }
        CHECK(worst <= 1e-4f * size);
        CHECK(moved >= 1e-2f * size);  // the pose is not the rest pose: the check means something
        ++tested;
    }
    CHECK(tested >= 2);  // Wuson_Run and Wuson_Walk
}

TEST_CASE("Testwuson.X at clip time 0 stays near its rest pose", "[anim_import]") {
    const std::string path = anim_asset("Testwuson.X");
    REQUIRE_ASSET(path);
    const ImportedAnimation a = import_animation(path);
    REQUIRE(a.skin);
    const Aabb rest = a.mesh.bounds();
    const float size = diagonal(a.mesh);
    for (size_t c = 0; c < a.skin->clips.size(); ++c) {
        INFO("clip " << a.clip_names[c]);
        const std::vector<glm::vec3> p = skinned(a, int(c), 0.f);
        for (const glm::vec3& v : p) {
            REQUIRE(std::isfinite(v.x + v.y + v.z));
            CHECK(glm::all(glm::greaterThanEqual(v, rest.min - 0.25f * size)));
            CHECK(glm::all(glm::lessThanEqual(v, rest.max + 0.25f * size)));
        }
    }
    // The bind clip holds the file's rest pose, which is its bind pose: skinning gives the rest.
    const auto bind = std::find(a.clip_names.begin(), a.clip_names.end(), "Wuson_Bind");
    REQUIRE(bind != a.clip_names.end());
    const std::vector<glm::vec3> p = skinned(a, int(bind - a.clip_names.begin()), 0.f);
    float worst = 0.f;
    for (size_t i = 0; i < p.size(); ++i)
        worst = std::max(worst, glm::length(p[i] - a.mesh.rest[i]));
    CHECK(worst <= 1e-4f * size);
}

TEST_CASE("MD2 keyframes: one shape per header frame, replayed exactly", "[anim_import]") {
    const float fps = 10.f;
    for (const char* name : {"faerie.md2", "sydney.md2"}) {
        const std::string path = anim_asset(name);
        REQUIRE_ASSET(path);
        INFO(path);
        const ImportedAnimation a = import_animation(path, fps);
        CHECK_FALSE(a.skin);
        REQUIRE(a.keyframes);
        const anim::KeyframeTrack& k = *a.keyframes;
        const int32_t header_frames = header_i32(read_bytes(path), 40);
        CHECK(header_frames > 150);
        REQUIRE(k.shapes.size() == size_t(header_frames));
        REQUIRE(k.times.size() == k.shapes.size());
        for (const auto& s : k.shapes) REQUIRE(s.size() == a.mesh.vertex_count());
        CHECK(k.shapes[0] == a.mesh.rest);
        CHECK(k.shapes[k.shapes.size() / 2] != k.shapes[0]);  // it does move
        CHECK_NOTHROW(check_mesh(a.mesh, path));

        const auto deformer =
            anim::make_keyframes(a.keyframes, anim::Playback{0.f, -1.f, 1.f, false});
        const anim::RestInfo info = anim::measure_rest(a.mesh.rest);
        const float size = diagonal(a.mesh);
        std::vector<glm::vec3> p(a.mesh.vertex_count());
        for (size_t i = 0; i < k.shapes.size(); ++i) {
            CHECK(k.times[i] == float(i) / fps);
            deformer->apply(p, info, float(i) / fps);
            CHECK(p == k.shapes[i]);
            if (i + 1 == k.shapes.size()) break;
            deformer->apply(p, info, (float(i) + 0.5f) / fps);
            float worst = 0.f;
            for (size_t v = 0; v < p.size(); ++v)
                worst = std::max(worst,
                                 glm::length(p[v] - 0.5f * (k.shapes[i][v] + k.shapes[i + 1][v])));
            // The blend weight is 0.5 up to the rounding of t in float (~1e-6 s at 20 s).
            CHECK(worst <= 1e-4f * size);
        }
    }
}

TEST_CASE("an MD2 welds vertices consistently across keyframes", "[anim_import]") {
    const std::string path = anim_asset("faerie.md2");
    REQUIRE_ASSET(path);
    const ImportedAnimation a = import_animation(path);
    // Assimp gives three vertices per triangle; welded, the file's own vertex list remains.
    CHECK(a.mesh.vertex_count() == size_t(header_i32(read_bytes(path), 24)));
    CHECK(a.mesh.triangle_count() == size_t(header_i32(read_bytes(path), 32)));
}

TEST_CASE("a static X file bakes node transforms, and an animated node carries its mesh",
          "[anim_import]") {
    drtest::TempDir dir;
    const std::string mesh =
        "  Mesh { 3; 0.0;0.0;0.0;, 1.0;0.0;0.0;, 0.0;1.0;0.0;; 1; 3;0,1,2;; }\n";
    const std::string header = "xof 0303txt 0032\n";
    // X matrices are row-vector style (the translation is the last row), and Assimp's X parser
    // wants a decimal point in every real number.
    const std::string frame =
        "Frame Root {\n  FrameTransformMatrix {\n"
        "1.0,0.0,0.0,0.0,0.0,1.0,0.0,0.0,0.0,0.0,1.0,0.0,10.0,0.0,0.0,1.0;;\n  }\n" +
        mesh + "}\n";
    const ImportedAnimation still = import_animation(dir.write("still.x", header + frame));
    CHECK_FALSE(still.skin);
    REQUIRE(still.mesh.vertex_count() == 3);
    CHECK(glm::length(still.mesh.rest[1] - glm::vec3(11, 0, 0)) < 1e-6f);

    const std::string anim =
        "AnimTicksPerSecond { 100; }\n"
        "AnimationSet Move {\n  Animation {\n    { Root }\n"
        "    AnimationKey { 2; 2; 0; 3; 10.0,0.0,0.0;;, 100; 3; 10.0,5.0,0.0;;; }\n  }\n}\n";
    const ImportedAnimation moving = import_animation(dir.write("moving.x", header + frame + anim));
    REQUIRE(moving.skin);
    REQUIRE(moving.clip_names.size() == 1);
    CHECK(moving.skin->clips[0].duration == Approx(1.f));
    REQUIRE(moving.mesh.vertex_count() == 3);
    CHECK(glm::length(moving.mesh.rest[1] - glm::vec3(11, 0, 0)) < 1e-5f);
    const auto deformer = anim::make_skinning(moving.skin, 0, anim::Playback{0.f, -1.f, 1.f, false},
                                              moving.mesh.rest);
    std::vector<glm::vec3> p = moving.mesh.rest;
    deformer->apply(p, anim::measure_rest(p), 1.f);
    CHECK(glm::length(p[1] - glm::vec3(11, 5, 0)) < 1e-5f);
    deformer->apply(p, anim::measure_rest(p), 0.5f);
    CHECK(glm::length(p[1] - glm::vec3(11, 2.5f, 0)) < 1e-5f);
}

TEST_CASE("MD3 keyframes: every frame of every surface, welded alike", "[anim_import]") {
    drtest::TempDir dir;
    const std::vector<glm::vec3> quad{{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
    std::vector<glm::vec3> lifted = quad;
    for (int i = 0; i < 4; ++i) lifted[size_t(i)].z += 0.5f * float(i);
    const std::string path =
        dir.write("quad.md3", make_md3({quad, lifted, quad}, {{0, 1, 2}, {0, 2, 3}}));
    const ImportedAnimation a = import_animation(path, 4.f);
    CHECK_FALSE(a.skin);
    REQUIRE(a.keyframes);
    REQUIRE(a.keyframes->shapes.size() == 3);
    CHECK(a.keyframes->times == std::vector<float>{0.f, 0.25f, 0.5f});
    CHECK(a.mesh.triangle_count() == 2);
    CHECK(a.mesh.vertex_count() == 4);  // Assimp's six corners, welded
    CHECK(a.keyframes->shapes[2] == a.keyframes->shapes[0]);
    // Quake is z-up and becomes y-up as Assimp does it: (x, y, z) -> (x, z, -y). Frame 1 lifts
    // corner i of the quad by i / 2.
    const auto y_up = [](glm::vec3 p) { return glm::vec3(p.x, p.z, -p.y); };
    for (size_t v = 0; v < 4; ++v) {
        const glm::vec3 rest = a.keyframes->shapes[0][v];
        const auto corner =
            std::find_if(quad.begin(), quad.end(), [&](glm::vec3 q) { return y_up(q) == rest; });
        REQUIRE(corner != quad.end());
        CHECK(a.keyframes->shapes[1][v] == y_up(lifted[size_t(corner - quad.begin())]));
    }
    const std::string good = drtest::read_text(path);
    for (size_t n : {size_t(50), size_t(107), size_t(200), good.size() - 1})
        require_input_error(dir.write("cut" + std::to_string(n) + ".md3", good.substr(0, n)));
    std::mt19937 rng(3);
    for (int trial = 0; trial < 200; ++trial) {  // the reader here, not Assimp's, must hold
        std::string flipped = good;
        for (int k = 0; k < 1 + trial % 8; ++k) flipped[rng() % flipped.size()] = char(rng());
        const std::string p = dir.write("flip.md3", flipped);
        try {
            check_mesh(import_animation(p).mesh, p);
        } catch (const InputError& e) {
            CHECK_THAT(e.what(), Catch::Contains(p));
        }
    }
    std::string bad = good;
    const int32_t frames = 5000;
    std::memcpy(bad.data() + 76, &frames, 4);
    require_input_error(dir.write("frames.md3", bad));
}

TEST_CASE("bad animation files are InputErrors naming the file", "[anim_import]") {
    drtest::TempDir dir;
    require_input_error(dir.file("missing.x"));
    require_input_error(dir.path().string());
    require_input_error(dir.write("empty.x", ""));
    require_input_error(dir.write("empty.md2", ""));
    std::mt19937 rng(7);
    std::string noise(4096, '\0');
    for (char& c : noise) c = char(rng());
    require_input_error(dir.write("noise.x", noise));
    require_input_error(dir.write("noise.md2", noise));
    require_input_error(dir.write("noise.fbx", noise));
    require_input_error(dir.write("noise.glb", noise));
    require_input_error(dir.write("fake.md2", "IDP2" + noise));  // right ident, garbage header
    // Only a line: nothing left once points and lines are dropped.
    require_input_error(dir.write(
        "line.x", "xof 0303txt 0032\nMesh { 2; 0.0;0.0;0.0;, 1.0;0.0;0.0;; 1; 2;0,1;; }\n"));
    // A text file that is no X file at all.
    require_input_error(dir.write("text.x", "hello, this is not a model\n"));
    CHECK_THROWS_AS(import_animation(dir.write("ok.md2", noise), 0.f), InputError);

    const std::string wuson = anim_asset("Testwuson.X");
    const std::string faerie = anim_asset("faerie.md2");
    REQUIRE_ASSET(wuson);
    REQUIRE_ASSET(faerie);
    const std::string x = read_bytes(wuson), md2 = read_bytes(faerie);
    for (size_t n : {size_t(10), size_t(100), x.size() / 3, x.size() / 2, x.size() - 1})
        require_input_error(dir.write("cut" + std::to_string(n) + ".x", x.substr(0, n)));
    for (size_t n : {size_t(10), size_t(67), size_t(68), md2.size() / 2, md2.size() - 1})
        require_input_error(dir.write("cut" + std::to_string(n) + ".md2", md2.substr(0, n)));
    for (int32_t frames : {0, -1, 100000, 0x7fffffff}) {
        std::string bad = md2;
        std::memcpy(bad.data() + 40, &frames, 4);
        require_input_error(dir.write("frames" + std::to_string(frames) + ".md2", bad));
    }
    std::string version = md2;
    version[4] = 9;
    require_input_error(dir.write("version.md2", version));
}

TEST_CASE("corrupted animation files never crash the importer", "[anim_import]") {
    const std::string wuson = anim_asset("Testwuson.X");
    const std::string faerie = anim_asset("faerie.md2");
    REQUIRE_ASSET(wuson);
    REQUIRE_ASSET(faerie);
    drtest::TempDir dir;
    std::mt19937 rng(11);
    for (const std::string& source : {wuson, faerie}) {
        const std::string bytes = read_bytes(source);
        const std::string ext = std::filesystem::path(source).extension().string();
        for (int trial = 0; trial < 12; ++trial) {
            std::string bad = bytes;
            for (int k = 0; k < 1 + trial * 4; ++k) bad[rng() % bad.size()] = char(rng());
            const std::string path = dir.write("flip" + std::to_string(trial) + ext, bad);
            INFO(path);
            try {
                const ImportedAnimation a = import_animation(path);
                CHECK_NOTHROW(check_mesh(a.mesh, path));  // what loads is sound
            } catch (const InputError& e) {
                CHECK_THAT(e.what(), Catch::Contains(path));
            }
        }
    }
}
