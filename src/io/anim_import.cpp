#include "io/anim_import.h"

#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <array>
#include <assimp/Importer.hpp>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <glm/gtc/type_ptr.hpp>
#include <numeric>
#include <optional>
#include <unordered_map>

#include "io/file_checks.h"

namespace dr {

namespace {

// Frames beyond this are garbage rather than animation (Quake's own limits are 512 for MD2 and
// 1024 for MD3), and each one costs a whole import.
constexpr int32_t kMaxKeyframes = 1024;

bool is_keyframe_format(const std::string& ext) {
    return ext == ".md2" || ext == ".md3";
}

// ---- Per-vertex keyframe headers: Assimp reads one frame per import and cannot say how many
// there are, so the count comes from the file itself, checked against its size.

struct HeaderLayout {
    const char* ident;
    int32_t version;
    size_t header_size, frames_at, frame_offset_at;
    int64_t frame_size_at;  // offset of a per-frame size field, or -1 when it is fixed
    int64_t fixed_frame_size;
};
// MD2: ident, version, skinwidth, skinheight, framesize, num_skins, num_xyz, num_st, num_tris,
// num_glcmds, num_frames (40), ofs_skins, ofs_st, ofs_tris, ofs_frames (56), ofs_glcmds, ofs_end.
constexpr HeaderLayout kMd2{"IDP2", 8, 68, 40, 56, 16, 0};
// MD3: ident, version, name[64], flags, num_frames (76), num_tags, num_surfaces, num_skins,
// ofs_frames (92), ...; a frame is 56 bytes (bounds, origin, radius, name).
constexpr HeaderLayout kMd3{"IDP3", 15, 108, 76, 92, -1, 56};

int32_t read_i32(const std::vector<char>& bytes, size_t at) {
    int32_t v = 0;
    std::memcpy(&v, bytes.data() + at, 4);  // both formats are little-endian, as is every target
    return v;
}

int keyframe_count(const std::string& path, const std::string& ext) {
    const HeaderLayout& h = ext == ".md2" ? kMd2 : kMd3;
    std::ifstream in(path, std::ios::binary | std::ios::ate);
    const int64_t size = in ? int64_t(in.tellg()) : -1;
    if (size < int64_t(h.header_size))
        throw InputError(path + ": too short for a " + ext + " header");
    std::vector<char> bytes(h.header_size);
    in.seekg(0);
    if (!in.read(bytes.data(), std::streamsize(bytes.size())))
        throw InputError(path + ": cannot read the " + ext + " header");
    if (std::memcmp(bytes.data(), h.ident, 4) != 0 || read_i32(bytes, 4) != h.version)
        throw InputError(path + ": not a " + ext + " file (bad ident or version)");
    const int64_t frames = read_i32(bytes, h.frames_at);
    const int64_t offset = read_i32(bytes, h.frame_offset_at);
    const int64_t frame_size =
        h.frame_size_at >= 0 ? read_i32(bytes, size_t(h.frame_size_at)) : h.fixed_frame_size;
    if (frames < 1 || frames > kMaxKeyframes)
        throw InputError(path + ": implausible frame count " + std::to_string(frames) +
                         " in the header");
    if (offset < int64_t(h.header_size) || frame_size <= 0 || offset + frames * frame_size > size)
        throw InputError(path + ": frames lie outside the file (truncated or corrupt)");
    return int(frames);
}

// ---- Conversions

glm::mat4 to_glm(const aiMatrix4x4& m) {
    // aiMatrix4x4 is row-major; glm reads column-major, so reading it gives the transpose.
    return glm::transpose(glm::make_mat4(&m.a1));
}
glm::vec3 to_glm(const aiVector3D& v) {
    return {v.x, v.y, v.z};
}
glm::quat to_glm(const aiQuaternion& q) {
    return glm::quat(q.w, q.x, q.y, q.z);
}

bool finite(const glm::mat4& m) {
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r)
            if (!std::isfinite(m[c][r])) return false;
    return true;
}

bool finite(const glm::vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}
bool finite(const glm::quat& q) {
    return finite(glm::vec3(q.x, q.y, q.z)) && std::isfinite(q.w);
}

bool nearly_equal(const glm::mat4& a, const glm::mat4& b) {
    float scale = 1.f, diff = 0.f;
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r) {
            scale = std::max({scale, std::abs(a[c][r]), std::abs(b[c][r])});
            diff = std::max(diff, std::abs(a[c][r] - b[c][r]));
        }
    return diff <= 1e-4f * scale;
}

// ---- The node hierarchy, flattened with parents before children.

struct Nodes {
    std::vector<const aiNode*> node;
    std::vector<int> parent;
    std::vector<glm::mat4> global;                 // rest transforms, node space -> scene space
    std::unordered_map<std::string, int> by_name;  // first node of each name
};

Nodes flatten(const aiScene& scene, const std::string& path) {
    Nodes n;
    std::vector<std::pair<const aiNode*, int>> stack{{scene.mRootNode, -1}};
    while (!stack.empty()) {  // iterative: a deep hierarchy in a hostile file must not overflow
        const auto [node, parent] = stack.back();
        stack.pop_back();
        const int id = int(n.node.size());
        const glm::mat4 local = to_glm(node->mTransformation);
        if (!finite(local))
            throw InputError(path + ": node '" + node->mName.C_Str() +
                             "' has a non-finite transform");
        n.node.push_back(node);
        n.parent.push_back(parent);
        n.global.push_back(parent >= 0 ? n.global[size_t(parent)] * local : local);
        n.by_name.emplace(node->mName.C_Str(), id);
        for (unsigned c = node->mNumChildren; c-- > 0;)
            if (node->mChildren[c]) stack.push_back({node->mChildren[c], id});
    }
    return n;
}

// Every (mesh, node) placement in node order. A skinned mesh ignores its node's transform, so a
// second placement of it would coincide with the first and is dropped.
std::vector<std::pair<unsigned, int>> placements(const aiScene& scene, const Nodes& nodes) {
    std::vector<std::pair<unsigned, int>> out;
    std::vector<bool> placed(scene.mNumMeshes, false);
    for (size_t i = 0; i < nodes.node.size(); ++i)
        for (unsigned k = 0; k < nodes.node[i]->mNumMeshes; ++k) {
            const unsigned m = nodes.node[i]->mMeshes[k];
            if (m >= scene.mNumMeshes || (placed[m] && scene.mMeshes[m]->HasBones())) continue;
            placed[m] = true;
            out.push_back({m, int(i)});
        }
    for (unsigned m = 0; m < scene.mNumMeshes; ++m)
        if (!placed[m]) out.push_back({m, 0});  // unreferenced meshes sit at the root
    return out;
}

// ---- Joints: one per node; a node needed with two different inverse binds (two meshes whose
// bind poses disagree) gets a duplicate joint with the same parent, rest and channels.

class JointTable {
  public:
    explicit JointTable(const Nodes& nodes) {
        for (size_t i = 0; i < nodes.node.size(); ++i) {
            anim::Joint j;
            j.name = nodes.node[i]->mName.C_Str();
            j.parent = nodes.parent[i];
            j.rest_local = to_glm(nodes.node[i]->mTransformation);
            joints_.push_back(j);
            source_.push_back(int(i));
            bound_.push_back(false);
        }
    }

    uint32_t joint(int node, const glm::mat4& inverse_bind) {
        if (!bound_[size_t(node)]) {
            bound_[size_t(node)] = true;
            joints_[size_t(node)].inverse_bind = inverse_bind;
            return uint32_t(node);
        }
        for (size_t j = 0; j < joints_.size(); ++j)
            if (source_[j] == node && nearly_equal(joints_[j].inverse_bind, inverse_bind))
                return uint32_t(j);
        anim::Joint dup = joints_[size_t(node)];
        dup.inverse_bind = inverse_bind;
        return append(dup, node);
    }

    // A bone without a node: a root that holds its vertices where they are bound (`bind` is
    // the inverse of `inverse_bind`).
    uint32_t orphan(const std::string& name, const glm::mat4& inverse_bind, const glm::mat4& bind) {
        anim::Joint j;
        j.name = name;
        j.rest_local = bind;
        j.inverse_bind = inverse_bind;
        return append(j, -1);
    }

    const std::vector<anim::Joint>& joints() const { return joints_; }
    const std::vector<int>& source_nodes() const { return source_; }

  private:
    uint32_t append(const anim::Joint& j, int node) {
        joints_.push_back(j);
        source_.push_back(node);
        bound_.push_back(true);
        return uint32_t(joints_.size() - 1);
    }

    std::vector<anim::Joint> joints_;
    std::vector<int> source_;  // the node each joint follows, -1 for orphans
    std::vector<bool> bound_;
};

// ---- Geometry

struct Merged {
    TriangleMesh mesh;
    std::vector<anim::VertexWeights> weights;  // filled only with a skin
};

// Appends the mesh's triangles (others were dropped by SortByPType) and its positions, mapped
// by `place` into the merged mesh's space.
void append_geometry(const aiMesh& m, const glm::mat4& place, Merged& out,
                     const std::string& path) {
    const uint32_t base = uint32_t(out.mesh.rest.size());
    for (unsigned v = 0; v < m.mNumVertices; ++v) {
        const glm::vec3 p(place * glm::vec4(to_glm(m.mVertices[v]), 1.f));
        // Checked here already: welding sorts positions, which must not be NaN.
        if (!finite(p))
            throw InputError(path + ": mesh '" + m.mName.C_Str() + "' has a non-finite vertex");
        out.mesh.rest.push_back(p);
    }
    for (unsigned f = 0; f < m.mNumFaces; ++f) {
        const aiFace& face = m.mFaces[f];
        if (face.mNumIndices != 3) continue;
        const glm::uvec3 t(face.mIndices[0], face.mIndices[1], face.mIndices[2]);
        if (t.x >= m.mNumVertices || t.y >= m.mNumVertices || t.z >= m.mNumVertices)
            throw InputError(path + ": a face of mesh '" + m.mName.C_Str() +
                             "' indexes a missing vertex");
        out.mesh.indices.push_back(t + base);
    }
}

// Where a skinned mesh's vertices go: if every bone maps the bind mesh to the scene by the same
// matrix C at the node rest pose (the rest pose is the bind pose), rest = C * v is exactly what
// skinning gives at rest; otherwise fall back on the mesh node's transform.
glm::mat4 skinned_placement(const aiMesh& m, const Nodes& nodes, int mesh_node) {
    std::optional<glm::mat4> common;
    for (unsigned b = 0; b < m.mNumBones; ++b) {
        const auto it = nodes.by_name.find(m.mBones[b]->mName.C_Str());
        if (it == nodes.by_name.end()) return nodes.global[size_t(mesh_node)];
        const glm::mat4 c = nodes.global[size_t(it->second)] * to_glm(m.mBones[b]->mOffsetMatrix);
        if (!common)
            common = c;
        else if (!nearly_equal(*common, c))
            return nodes.global[size_t(mesh_node)];
    }
    return common ? *common : nodes.global[size_t(mesh_node)];
}

glm::mat4 checked_inverse(const glm::mat4& m, const std::string& what, const std::string& path) {
    const glm::mat4 inv = glm::inverse(m);
    if (!finite(inv) || !finite(m) || std::abs(glm::determinant(m)) < 1e-30f)
        throw InputError(path + ": " + what + " is not invertible");
    return inv;
}

// Weights of one mesh's vertices. Rest positions are `place * v` while the file's offset
// matrices expect v, so each bone's inverse bind is offset * place^-1: skinning then gives
// global * offset * v as the file means. Unweighted vertices follow the mesh's node.
void append_weights(const aiMesh& m, const glm::mat4& place, int mesh_node, const Nodes& nodes,
                    JointTable& joints, Merged& out, const std::string& path) {
    const glm::mat4 unplace = checked_inverse(
        place, std::string("the placement of mesh '") + m.mName.C_Str() + "'", path);
    std::vector<std::vector<std::pair<uint32_t, float>>> influences(m.mNumVertices);
    for (unsigned b = 0; b < m.mNumBones; ++b) {
        const aiBone& bone = *m.mBones[b];
        const glm::mat4 inverse_bind = to_glm(bone.mOffsetMatrix) * unplace;
        if (!finite(inverse_bind))
            throw InputError(path + ": bone '" + bone.mName.C_Str() + "' has a non-finite offset");
        const auto it = nodes.by_name.find(bone.mName.C_Str());
        const std::string name = bone.mName.C_Str();
        const uint32_t j =
            it != nodes.by_name.end()
                ? joints.joint(it->second, inverse_bind)
                : joints.orphan(name, inverse_bind,
                                checked_inverse(inverse_bind, "bone '" + name + "'", path));
        for (unsigned w = 0; w < bone.mNumWeights; ++w) {
            const aiVertexWeight& vw = bone.mWeights[w];
            if (vw.mVertexId < m.mNumVertices && std::isfinite(vw.mWeight) && vw.mWeight > 0.f)
                influences[vw.mVertexId].push_back({j, vw.mWeight});
        }
    }
    // Unweighted vertices follow the mesh's node: they sit at rest when it does.
    std::optional<uint32_t> fallback;
    const auto node_joint = [&] {
        if (!fallback) {
            const aiNode& n = *nodes.node[size_t(mesh_node)];
            fallback = joints.joint(
                mesh_node,
                checked_inverse(nodes.global[size_t(mesh_node)],
                                std::string("the transform of node '") + n.mName.C_Str() + "'",
                                path));
        }
        return *fallback;
    };
    for (auto& inf : influences) {
        const uint32_t unweighted = inf.empty() ? node_joint() : 0;
        out.weights.push_back(anim::normalized_weights(std::move(inf), unweighted));
    }
}

// ---- Welding: Assimp splits vertices at normal and texture seams; this renderer recomputes
// normals from shared vertices, so vertices whose rows (everything that decides where they go,
// in every frame) are equal are merged. Triangle order is kept; vertices keep first-use order.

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

void weld(Merged& m, std::vector<std::vector<glm::vec3>>* shapes) {
    const size_t n = m.mesh.rest.size();
    const size_t frames = shapes ? shapes->size() : 1;
    const size_t stride = 3 * frames + (m.weights.empty() ? 0 : 8);
    std::vector<float> rows;
    rows.reserve(n * stride);
    for (size_t i = 0; i < n; ++i) {
        for (size_t f = 0; f < frames; ++f) {
            const glm::vec3& p = shapes ? (*shapes)[f][i] : m.mesh.rest[i];
            rows.insert(rows.end(), {p.x, p.y, p.z});
        }
        if (m.weights.empty()) continue;
        const anim::VertexWeights& w = m.weights[i];
        for (int k = 0; k < 4; ++k) rows.push_back(float(w.joint[k]));  // exact below 2^24 joints
        for (int k = 0; k < 4; ++k) rows.push_back(w.weight[k]);
    }
    uint32_t count = 0;
    const std::vector<uint32_t> id = weld_map(n, stride, rows, count);
    m.mesh.rest = compact(m.mesh.rest, id, count);
    if (!m.weights.empty()) m.weights = compact(m.weights, id, count);
    if (shapes)
        for (auto& s : *shapes) s = compact(s, id, count);
    for (glm::uvec3& t : m.mesh.indices) t = glm::uvec3(id[t.x], id[t.y], id[t.z]);
}

// ---- Clips

template <class Key, class Value, class Convert>
void read_keys(const Key* keys, unsigned n, double tps, std::vector<float>& times,
               std::vector<Value>& values, Convert convert, const std::string& where) {
    std::vector<unsigned> order(n);
    std::iota(order.begin(), order.end(), 0u);
    // Sorted as pose() needs; a stable sort keeps the file's order among equal times.
    std::stable_sort(order.begin(), order.end(),
                     [&](unsigned a, unsigned b) { return keys[a].mTime < keys[b].mTime; });
    for (unsigned k : order) {
        const float t = float(keys[k].mTime / tps);
        const Value v = convert(keys[k].mValue);
        if (!std::isfinite(t) || !finite(v)) throw InputError(where + " has a non-finite key");
        times.push_back(t);
        values.push_back(v);
    }
}

anim::Channel read_channel(const aiNodeAnim& a, double tps, const std::string& where) {
    anim::Channel ch;
    const auto vec = [](const aiVector3D& v) { return to_glm(v); };
    read_keys(a.mPositionKeys, a.mPositionKeys ? a.mNumPositionKeys : 0, tps, ch.position_times,
              ch.positions, vec, where);
    read_keys(a.mScalingKeys, a.mScalingKeys ? a.mNumScalingKeys : 0, tps, ch.scale_times,
              ch.scales, vec, where);
    const auto quat = [](const aiQuaternion& q) {
        const glm::quat g = to_glm(q);
        return glm::dot(g, g) > 0.f ? glm::normalize(g) : glm::quat(1, 0, 0, 0);
    };
    read_keys(a.mRotationKeys, a.mRotationKeys ? a.mNumRotationKeys : 0, tps, ch.rotation_times,
              ch.rotations, quat, where);
    return ch;
}

anim::Clip read_clip(const aiAnimation& a, size_t index, const Nodes& nodes,
                     const JointTable& joints, const std::string& path) {
    anim::Clip clip;
    clip.name = a.mName.length > 0 ? a.mName.C_Str() : std::to_string(index);
    const double tps =
        a.mTicksPerSecond > 0 && std::isfinite(a.mTicksPerSecond) ? a.mTicksPerSecond : 25.0;
    double last = std::isfinite(a.mDuration) ? std::max(0.0, a.mDuration / tps) : 0.0;
    clip.channels.resize(joints.joints().size());
    for (unsigned c = 0; c < a.mNumChannels; ++c) {
        if (!a.mChannels[c]) continue;
        const aiNodeAnim& na = *a.mChannels[c];
        const auto it = nodes.by_name.find(na.mNodeName.C_Str());
        if (it == nodes.by_name.end()) continue;  // animates nothing that is drawn
        const anim::Channel ch = read_channel(na, tps, path + ": clip '" + clip.name + "'");
        for (const auto* times : {&ch.position_times, &ch.rotation_times, &ch.scale_times})
            if (!times->empty()) last = std::max(last, double(times->back()));
        for (size_t j = 0; j < joints.source_nodes().size(); ++j)
            if (joints.source_nodes()[j] == it->second) clip.channels[j] = ch;
    }
    clip.duration = float(last);
    return clip;
}

// ---- Scenes

constexpr unsigned kBaseFlags = aiProcess_Triangulate | aiProcess_LimitBoneWeights |
                                aiProcess_SortByPType | aiProcess_ValidateDataStructure;

void configure(Assimp::Importer& importer) {
    importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE,
                                aiPrimitiveType_POINT | aiPrimitiveType_LINE);
    importer.SetPropertyInteger(AI_CONFIG_PP_LBW_MAX_WEIGHTS, 4);
    // Bones without geometry would otherwise become a drawn dummy skeleton.
    importer.SetPropertyBool(AI_CONFIG_IMPORT_NO_SKELETON_MESHES, true);
}

// Assimp's parser errors may quote a long stretch of the file, binary bytes and all; an
// InputError is one readable line.
std::string one_line(const char* text) {
    constexpr size_t kMax = 200;
    std::string s(text ? text : "");
    for (char& c : s)
        if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = ' ';
    if (s.size() > kMax) s = s.substr(0, kMax) + "...";
    return s;
}

const aiScene& read_scene(Assimp::Importer& importer, const std::string& path, unsigned flags) {
    const aiScene* scene = nullptr;
    try {
        scene = importer.ReadFile(path, flags);
    } catch (const std::exception& e) {  // Assimp normally catches its own; be sure
        throw InputError(path + ": Assimp failed: " + one_line(e.what()));
    }
    if (!scene) {
        const std::string why = one_line(importer.GetErrorString());
        throw InputError(path +
                         ": Assimp cannot import it: " + (why.empty() ? "unknown error" : why));
    }
    if (!scene->mRootNode) throw InputError(path + ": Assimp returned no scene");
    return *scene;
}

bool needs_skin(const aiScene& scene) {
    for (unsigned m = 0; m < scene.mNumMeshes; ++m)
        if (scene.mMeshes[m]->HasBones()) return true;
    for (unsigned a = 0; a < scene.mNumAnimations; ++a)
        if (scene.mAnimations[a]->mNumChannels > 0) return true;
    return false;
}

// Static geometry: every placement baked into scene space.
Merged bake(const aiScene& scene, const std::string& path) {
    const Nodes nodes = flatten(scene, path);
    Merged out;
    for (const auto& [m, node] : placements(scene, nodes))
        append_geometry(*scene.mMeshes[m], nodes.global[size_t(node)], out, path);
    return out;
}

// Skinned (or node-animated) geometry. Rest positions are in scene space at the rest pose;
// a mesh without bones is bound wholly to its node's joint with inverse bind = its rest global
// transform's inverse, so it follows the node's animation rigidly and sits at rest when the
// node does.
Merged rig(const aiScene& scene, const std::string& path, anim::Skin& skin) {
    const Nodes nodes = flatten(scene, path);
    JointTable joints(nodes);
    Merged out;
    for (const auto& [m, node] : placements(scene, nodes)) {
        const aiMesh& mesh = *scene.mMeshes[m];
        const glm::mat4 place =
            mesh.HasBones() ? skinned_placement(mesh, nodes, node) : nodes.global[size_t(node)];
        append_geometry(mesh, place, out, path);
        append_weights(mesh, place, node, nodes, joints, out, path);
    }
    skin.joints = joints.joints();
    for (unsigned a = 0; a < scene.mNumAnimations; ++a)
        if (scene.mAnimations[a])
            skin.clips.push_back(read_clip(*scene.mAnimations[a], a, nodes, joints, path));
    return out;
}

void finish(Merged& merged, const std::string& path) {
    if (merged.mesh.indices.empty()) throw InputError(path + ": has no triangles");
    merged.mesh.current = merged.mesh.rest;
    check_mesh(merged.mesh, path);
}

ImportedAnimation import_skeletal(const std::string& path) {
    Assimp::Importer importer;
    configure(importer);
    const aiScene& scene = read_scene(importer, path, kBaseFlags | aiProcess_JoinIdenticalVertices);
    ImportedAnimation result;
    Merged merged;
    if (needs_skin(scene)) {
        auto skin = std::make_shared<anim::Skin>();
        merged = rig(scene, path, *skin);
        weld(merged, nullptr);
        skin->weights = std::move(merged.weights);
        for (const anim::Clip& c : skin->clips) result.clip_names.push_back(c.name);
        result.skin = std::move(skin);
    } else {
        merged = bake(scene, path);
        weld(merged, nullptr);
    }
    finish(merged, path);
    result.mesh = std::move(merged.mesh);
    return result;
}

// A per-vertex animated file: frame 0's merged mesh and every frame's positions.
struct FrameSet {
    Merged first;
    std::vector<std::vector<glm::vec3>> shapes;
};

// MD2 through Assimp, one import per keyframe; every frame must share frame 0's triangles. No
// vertex joining: it works on one frame's positions and could weld frames differently.
FrameSet md2_frames(const std::string& path, int frames) {
    Assimp::Importer importer;
    configure(importer);
    FrameSet out;
    for (int f = 0; f < frames; ++f) {
        importer.SetPropertyInteger(AI_CONFIG_IMPORT_MD2_KEYFRAME, f);
        Merged frame = bake(read_scene(importer, path, kBaseFlags), path);
        if (f == 0)
            out.first = frame;
        else if (frame.mesh.indices != out.first.mesh.indices ||
                 frame.mesh.rest.size() != out.first.mesh.rest.size())
            throw InputError(path + ": keyframe " + std::to_string(f) +
                             " has other triangles than keyframe 0");
        out.shapes.push_back(std::move(frame.mesh.rest));
    }
    return out;
}

// MD3 is read here: Assimp's MD3 loader (5.2 and later) checks AI_CONFIG_IMPORT_MD3_KEYFRAME
// against the frame count but always returns frame 0's vertices. Like Assimp, z-up becomes
// y-up and triangles are flipped.
class Md3Reader {
  public:
    Md3Reader(const std::string& path, int frames) : path_(path), frames_(frames) {
        std::ifstream in(path, std::ios::binary);
        bytes_.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }

    FrameSet read() {
        FrameSet out;
        out.shapes.resize(size_t(frames_));
        const int32_t surfaces = i32(84);
        if (surfaces > 256) fail("implausible surface count");
        int64_t at = i32(100);  // ofs_surfaces
        for (int32_t s = 0; s < surfaces; ++s) at = surface(at, out);
        out.first.mesh.rest = out.shapes[0];
        return out;
    }

  private:
    // Surface header: ident, name[64], flags, num_frames (72), num_shaders, num_verts (80),
    // num_triangles (84), ofs_triangles (88), ofs_shaders, ofs_st, ofs_xyznormal (100),
    // ofs_end (104); offsets are relative to the surface.
    int64_t surface(int64_t at, FrameSet& out) {
        if (std::memcmp(span(at, 108), "IDP3", 4) != 0) fail("bad surface ident");
        const int64_t nv = i32(at + 80), nt = i32(at + 84), end = i32(at + 104);
        if (i32(at + 72) != frames_) fail("a surface's frame count differs from the header's");
        if (nv < 0 || nt < 0 || end < 108) fail("bad surface header");
        const char* tris = span(at + i32(at + 88), 12 * nt);
        const char* xyz = span(at + i32(at + 100), 8 * nv * frames_);
        const uint32_t base = uint32_t(out.shapes[0].size());
        for (int64_t t = 0; t < nt; ++t) {
            glm::ivec3 v;
            std::memcpy(&v, tris + 12 * t, 12);
            if (glm::any(glm::lessThan(v, glm::ivec3(0))) ||
                glm::any(glm::greaterThanEqual(v, glm::ivec3(int32_t(nv)))))
                fail("a triangle indexes a missing vertex");
            out.first.mesh.indices.push_back(glm::uvec3(v.x, v.z, v.y) + base);
        }
        for (int64_t f = 0; f < frames_; ++f)
            for (int64_t v = 0; v < nv; ++v) {
                int16_t p[3];
                std::memcpy(p, xyz + 8 * (f * nv + v), 6);
                out.shapes[size_t(f)].push_back(glm::vec3(p[0], p[2], -p[1]) / 64.f);
            }
        return at + end;
    }

    const char* span(int64_t at, int64_t n) const {
        if (at < 0 || n < 0 || at > int64_t(bytes_.size()) || n > int64_t(bytes_.size()) - at)
            fail("data lies outside the file (truncated or corrupt)");
        return bytes_.data() + at;
    }
    int32_t i32(int64_t at) const {
        int32_t v;
        std::memcpy(&v, span(at, 4), 4);
        return v;
    }
    [[noreturn]] void fail(const std::string& why) const {
        throw InputError(path_ + ": MD3 " + why);
    }

    const std::string& path_;
    int frames_;
    std::string bytes_;
};

ImportedAnimation import_keyframed(const std::string& path, const std::string& ext, float fps) {
    const int frames = keyframe_count(path, ext);
    FrameSet set = ext == ".md2" ? md2_frames(path, frames) : Md3Reader(path, frames).read();
    weld(set.first, &set.shapes);
    auto track = std::make_shared<anim::KeyframeTrack>();
    for (int f = 0; f < frames; ++f) track->times.push_back(float(f) / fps);
    set.first.mesh.rest = set.shapes[0];
    track->shapes = std::move(set.shapes);
    finish(set.first, path);
    ImportedAnimation result;
    result.mesh = std::move(set.first.mesh);
    result.keyframes = std::move(track);
    return result;
}

}  // namespace

bool is_animation_file(const std::string& path) {
    static const std::array<const char*, 7> kExtensions{".x",   ".fbx", ".gltf", ".glb",
                                                        ".dae", ".md2", ".md3"};
    const std::string ext = lower_extension(path);
    return std::any_of(kExtensions.begin(), kExtensions.end(),
                       [&](const char* e) { return ext == e; });
}

ImportedAnimation import_animation(const std::string& path, float keyframe_fps) {
    if (!(keyframe_fps > 0.f) || !std::isfinite(keyframe_fps))
        throw InputError(path + ": keyframe rate must be a positive number of frames per second");
    check_readable_file(path, "animation file");
    const std::string ext = lower_extension(path);
    try {
        return is_keyframe_format(ext) ? import_keyframed(path, ext, keyframe_fps)
                                       : import_skeletal(path);
    } catch (const std::bad_alloc&) {
        throw InputError(path + ": too large to import (out of memory)");
    }
}

}  // namespace dr
