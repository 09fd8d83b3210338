#include "io/assimp_import.h"

#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <cmath>
#include <glm/gtc/type_ptr.hpp>
#include <numeric>
#include <optional>
#include <unordered_map>

#include "io/gltf_samplers.h"
#include "io/vertex_weld.h"

namespace dr {

namespace {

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

// One placement of a file's mesh in the merged mesh: its vertices start at `first`, in order.
struct Placed {
    unsigned mesh;
    int node;
    uint32_t first;
    glm::mat4 place;
};

struct Merged {
    TriangleMesh mesh;
    std::vector<anim::VertexWeights> weights;  // filled only with a skin
    std::vector<Placed> placed;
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

// ---- Shape keys

bool has_morph_targets(const aiScene& scene) {
    for (unsigned m = 0; m < scene.mNumMeshes; ++m)
        if (scene.mMeshes[m]->mNumAnimMeshes > 0) return true;
    return false;
}

// Shape 0 is the rest pose, then one whole absolute shape per target of every placement, in
// placement order (Assimp gives targets as absolute positions). Welding compares vertices in
// every shape, so it joins only vertices that every target moves alike.
struct TargetShapes {
    std::vector<std::vector<glm::vec3>> shapes;
    std::vector<uint32_t> first_target;  // per placement: the index of its first target
    std::vector<float> default_weights;
};

std::vector<glm::vec3> target_shape(const aiMesh& m, const aiAnimMesh* am, const Placed& p,
                                    const std::vector<glm::vec3>& rest, const std::string& path) {
    std::vector<glm::vec3> shape = rest;
    if (!am || !am->mVertices) return shape;  // a target of normals only moves no vertex
    if (am->mNumVertices != m.mNumVertices)
        throw InputError(path + ": a morph target of mesh '" + m.mName.C_Str() + "' has " +
                         std::to_string(am->mNumVertices) + " vertices, the mesh has " +
                         std::to_string(m.mNumVertices));
    for (unsigned v = 0; v < m.mNumVertices; ++v) {
        const glm::vec3 q(p.place * glm::vec4(to_glm(am->mVertices[v]), 1.f));
        if (!finite(q))
            throw InputError(path + ": a morph target of mesh '" + m.mName.C_Str() +
                             "' has a non-finite vertex");
        shape[p.first + v] = q;
    }
    return shape;
}

TargetShapes target_shapes(const aiScene& scene, const Merged& merged, const std::string& path) {
    TargetShapes out;
    out.shapes.push_back(merged.mesh.rest);
    for (const Placed& p : merged.placed) {
        const aiMesh& m = *scene.mMeshes[p.mesh];
        out.first_target.push_back(uint32_t(out.default_weights.size()));
        for (unsigned a = 0; a < m.mNumAnimMeshes; ++a) {
            const aiAnimMesh* am = m.mAnimMeshes[a];
            out.shapes.push_back(target_shape(m, am, p, merged.mesh.rest, path));
            const bool usable = am && std::isfinite(am->mWeight);
            out.default_weights.push_back(usable ? float(am->mWeight) : 0.f);
        }
    }
    return out;
}

// Each welded target as its offsets from the rest shape, where it has any.
std::vector<anim::MorphTarget> target_offsets(const std::vector<std::vector<glm::vec3>>& shapes) {
    std::vector<anim::MorphTarget> out(shapes.size() - 1);
    for (size_t i = 1; i < shapes.size(); ++i)
        for (size_t v = 0; v < shapes[0].size(); ++v) {
            const glm::vec3 d = shapes[i][v] - shapes[0][v];
            if (d == glm::vec3(0)) continue;
            out[i - 1].vertices.push_back(uint32_t(v));
            out[i - 1].offsets.push_back(d);
        }
    return out;
}

// Assimp 5.2 reads a glTF CUBICSPLINE weight sampler of n targets as 3n - 2 values per key,
// starting one past the key's in-tangents: the key's own weights are values n - 1 ... 2n - 2.
// Its tangents are partly lost, so where the file's own sampler cannot be read (gltf_samplers.h)
// such keys interpolate linearly between the key weights.
bool cubic_layout(const aiMeshMorphAnim& ma, unsigned n) {
    if (n < 2 || ma.mNumKeys == 0) return false;
    for (unsigned k = 0; k < ma.mNumKeys; ++k)
        if (ma.mKeys[k].mNumValuesAndWeights != 3 * n - 2) return false;
    return true;
}

// The weights of one placement's n targets, first..first+n-1, as one track of weight vectors. A
// target a key leaves out keeps its default weight at that key.
anim::WeightTrack read_weight_track(const aiMeshMorphAnim& ma, uint32_t first, unsigned n,
                                    const std::vector<float>& defaults, double tps,
                                    const std::string& where) {
    anim::WeightTrack track;
    for (unsigned j = 0; j < n; ++j) track.targets.push_back(first + j);
    std::vector<unsigned> order(ma.mNumKeys);
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(),
                     [&](unsigned a, unsigned b) { return ma.mKeys[a].mTime < ma.mKeys[b].mTime; });
    const bool cubic = cubic_layout(ma, n);
    for (unsigned k : order) {
        const aiMeshMorphKey& key = ma.mKeys[k];
        const float t = float(key.mTime / tps);
        if (!std::isfinite(t)) throw InputError(where + " has a non-finite key time");
        std::vector<float> value(defaults.begin() + first, defaults.begin() + first + n);
        for (unsigned i = 0; key.mWeights && (cubic || key.mValues) && i < key.mNumValuesAndWeights;
             ++i) {
            if (cubic && (i + 1 < n || i + 1 >= 2 * n)) continue;  // a tangent
            const unsigned j = cubic ? i + 1 - n : key.mValues[i];
            if (j >= n) continue;
            const float w = float(key.mWeights[i]);
            if (!std::isfinite(w)) throw InputError(where + " has a non-finite weight");
            value[j] = w;
        }
        track.weights.times.push_back(t);
        track.weights.values.push_back(std::move(value));
    }
    return track;
}

anim::MorphClip read_morph_clip(const aiAnimation& a, size_t index, const aiScene& scene,
                                const Nodes& nodes, const std::vector<Placed>& placed,
                                const TargetShapes& targets, const std::vector<GltfAnimation>& gltf,
                                const std::string& path) {
    anim::MorphClip clip;
    clip.name = a.mName.length > 0 ? a.mName.C_Str() : std::to_string(index);
    const double tps =
        a.mTicksPerSecond > 0 && std::isfinite(a.mTicksPerSecond) ? a.mTicksPerSecond : 25.0;
    double last = std::isfinite(a.mDuration) ? std::max(0.0, a.mDuration / tps) : 0.0;
    const std::string where = path + ": clip '" + clip.name + "'";
    for (unsigned c = 0; c < a.mNumMorphMeshChannels; ++c) {
        const aiMeshMorphAnim* ma = a.mMorphMeshChannels[c];
        if (!ma || !ma->mKeys) continue;
        // The channel names the node whose meshes' weights it keys (glTF), or the mesh itself.
        for (size_t p = 0; p < placed.size(); ++p) {
            const aiMesh& mesh = *scene.mMeshes[placed[p].mesh];
            const unsigned n = mesh.mNumAnimMeshes;
            const bool named =
                nodes.node[size_t(placed[p].node)]->mName == ma->mName || mesh.mName == ma->mName;
            if (n == 0 || !named) continue;
            clip.tracks.push_back(read_weight_track(*ma, targets.first_target[p], n,
                                                    targets.default_weights, tps, where));
            // A glTF file's own sampler, with its interpolation and tangents, where it has one.
            const GltfChannel* g = find_gltf_channel(gltf, index, ma->mName.C_Str(), "weights");
            if (g && g->width == int(n)) clip.tracks.back().weights = weight_keys(*g);
            const std::vector<float>& times = clip.tracks.back().weights.times;
            if (!times.empty()) last = std::max(last, double(times.back()));
        }
    }
    clip.duration = float(last);
    return clip;
}

// Welds the merged mesh with its targets and returns its morph: targets, default weights and one
// clip per animation of the file (so clip i is animation i, as the skin's clips are).
std::shared_ptr<anim::Morph> weld_with_targets(const aiScene& scene, Merged& merged,
                                               const std::string& path) {
    TargetShapes targets = target_shapes(scene, merged, path);
    weld_vertices(merged.mesh, merged.weights, &targets.shapes);
    auto morph = std::make_shared<anim::Morph>();
    morph->targets = target_offsets(targets.shapes);
    morph->default_weights = targets.default_weights;
    const Nodes nodes = flatten(scene, path);
    const std::vector<GltfAnimation> gltf = read_gltf_animations(path);
    for (unsigned a = 0; a < scene.mNumAnimations; ++a)
        if (scene.mAnimations[a])
            morph->clips.push_back(read_morph_clip(*scene.mAnimations[a], a, scene, nodes,
                                                   merged.placed, targets, gltf, path));
    return morph;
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
    for (const auto& [m, node] : placements(scene, nodes)) {
        out.placed.push_back({m, node, uint32_t(out.mesh.rest.size()), nodes.global[size_t(node)]});
        append_geometry(*scene.mMeshes[m], nodes.global[size_t(node)], out, path);
    }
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
        out.placed.push_back({m, node, uint32_t(out.mesh.rest.size()), place});
        append_geometry(mesh, place, out, path);
        append_weights(mesh, place, node, nodes, joints, out, path);
    }
    skin.joints = joints.joints();
    for (unsigned a = 0; a < scene.mNumAnimations; ++a)
        if (scene.mAnimations[a])
            skin.clips.push_back(read_clip(*scene.mAnimations[a], a, nodes, joints, path));
    return out;
}

}  // namespace

ImportedAnimation import_with_assimp(const std::string& path) {
    Assimp::Importer importer;
    configure(importer);
    // Assimp's joining compares only the base positions; with targets, welding below joins.
    const aiScene* read = &read_scene(importer, path, kBaseFlags);
    const bool morphs = has_morph_targets(*read);
    if (!morphs) read = importer.ApplyPostProcessing(aiProcess_JoinIdenticalVertices);
    if (!read) throw InputError(path + ": Assimp cannot join its vertices");
    const aiScene& scene = *read;
    ImportedAnimation result;
    Merged merged;
    std::shared_ptr<anim::Skin> skin;
    if (needs_skin(scene)) {
        skin = std::make_shared<anim::Skin>();
        merged = rig(scene, path, *skin);
    } else {
        merged = bake(scene, path);
    }
    if (morphs) {
        result.morph = weld_with_targets(scene, merged, path);
        for (const anim::MorphClip& c : result.morph->clips) result.clip_names.push_back(c.name);
    } else {
        weld_vertices(merged.mesh, merged.weights);
    }
    if (skin) {
        skin->weights = std::move(merged.weights);
        result.clip_names.clear();
        for (const anim::Clip& c : skin->clips) result.clip_names.push_back(c.name);
        result.skin = std::move(skin);
    }
    result.mesh = std::move(merged.mesh);
    return result;
}

namespace {

// ---- Node animation as instances

void check_scene_mesh(const aiMesh& m, const std::string& path) {
    const std::string name = m.mName.C_Str();
    if (m.HasBones())
        throw InputError(path + ": mesh '" + name +
                         "' has bones; a scene of instances plays node animation only (import "
                         "the file as one mesh to play its skin)");
    if (m.mNumAnimMeshes > 0)
        throw InputError(path + ": mesh '" + name +
                         "' has shape keys; a scene of instances plays node animation only "
                         "(import the file as one mesh to play them)");
}

TriangleMesh scene_mesh(const aiMesh& m, const std::string& path) {
    check_scene_mesh(m, path);
    Merged one;
    append_geometry(m, glm::mat4(1), one, path);
    weld_vertices(one.mesh, one.weights);
    one.mesh.current = one.mesh.rest;
    return std::move(one.mesh);
}

// The static transform's parts, for the parts a channel leaves unkeyed.
struct Trs {
    glm::vec3 translate, scale;
    glm::quat rotate;
};
Trs decompose(const glm::mat4& m) {
    const glm::vec3 s(glm::length(glm::vec3(m[0])), glm::length(glm::vec3(m[1])),
                      glm::length(glm::vec3(m[2])));
    const bool regular = s.x > 0.f && s.y > 0.f && s.z > 0.f;
    const glm::mat3 r =
        regular ? glm::mat3(glm::vec3(m[0]) / s.x, glm::vec3(m[1]) / s.y, glm::vec3(m[2]) / s.z)
                : glm::mat3(1);
    return {glm::vec3(m[3]), s, glm::normalize(glm::quat_cast(r))};
}

template <class K, class V>
void hold(K& keys, const V& value) {
    keys.times = {0.f};
    keys.values = {value};
}

// Assimp 5.2 keeps no sampler interpolation: its keys are the key values (for a glTF
// CUBICSPLINE sampler too, without the tangents), played as linear and slerp unless the glTF
// file's own samplers replace them (use_gltf_samplers).
NodeChannel scene_channel(const aiNodeAnim& a, int32_t node, const glm::mat4& local, double tps,
                          const std::string& where) {
    const anim::Channel ch = read_channel(a, tps, where);
    const Trs rest = decompose(local);
    NodeChannel out;
    out.node = node;
    out.translate.times = ch.position_times;
    out.translate.values = ch.positions;
    out.scale.times = ch.scale_times;
    out.scale.values = ch.scales;
    out.rotate.times = ch.rotation_times;
    out.rotate.values = ch.rotations;
    if (out.translate.empty()) hold(out.translate, rest.translate);
    if (out.scale.empty()) hold(out.scale, rest.scale);
    if (out.rotate.empty()) hold(out.rotate, rest.rotate);
    return out;
}

// A glTF file's own samplers replace Assimp's keys where it has them: they keep their
// interpolation and tangents.
void use_gltf_samplers(NodeChannel& ch, const std::vector<GltfAnimation>& gltf, size_t index,
                       const std::string& node) {
    if (const GltfChannel* g = find_gltf_channel(gltf, index, node, "translation"))
        if (g->width == 3) ch.translate = vec3_keys(*g);
    if (const GltfChannel* g = find_gltf_channel(gltf, index, node, "scale"))
        if (g->width == 3) ch.scale = vec3_keys(*g);
    if (const GltfChannel* g = find_gltf_channel(gltf, index, node, "rotation"))
        if (g->width == 4) ch.rotate = rotation_keys(*g);
}

NodeClip scene_clip(const aiAnimation& a, size_t index, const Nodes& nodes,
                    const std::vector<GltfAnimation>& gltf, const std::string& path) {
    NodeClip clip;
    clip.name = a.mName.length > 0 ? a.mName.C_Str() : std::to_string(index);
    const double tps =
        a.mTicksPerSecond > 0 && std::isfinite(a.mTicksPerSecond) ? a.mTicksPerSecond : 25.0;
    double last = std::isfinite(a.mDuration) ? std::max(0.0, a.mDuration / tps) : 0.0;
    for (unsigned c = 0; c < a.mNumChannels; ++c) {
        if (!a.mChannels[c]) continue;
        const auto it = nodes.by_name.find(a.mChannels[c]->mNodeName.C_Str());
        if (it == nodes.by_name.end()) continue;  // animates nothing that is drawn
        clip.channels.push_back(scene_channel(
            *a.mChannels[c], it->second, to_glm(nodes.node[size_t(it->second)]->mTransformation),
            tps, path + ": clip '" + clip.name + "'"));
        use_gltf_samplers(clip.channels.back(), gltf, index, a.mChannels[c]->mNodeName.C_Str());
        const NodeChannel& ch = clip.channels.back();
        for (const auto* times : {&ch.translate.times, &ch.rotate.times, &ch.scale.times})
            last = std::max(last, double(times->back()));
    }
    clip.duration = float(last);
    return clip;
}

}  // namespace

ImportedScene import_scene_with_assimp(const std::string& path) {
    Assimp::Importer importer;
    configure(importer);
    const aiScene& scene = read_scene(importer, path, kBaseFlags | aiProcess_JoinIdenticalVertices);
    const Nodes nodes = flatten(scene, path);
    ImportedScene out;
    std::vector<int32_t> mesh_index(scene.mNumMeshes, -1);
    for (unsigned m = 0; m < scene.mNumMeshes; ++m) {
        TriangleMesh mesh = scene_mesh(*scene.mMeshes[m], path);
        if (mesh.indices.empty()) continue;  // points and lines only
        mesh_index[m] = int32_t(out.meshes.size());
        out.meshes.push_back(std::move(mesh));
        const char* name = scene.mMeshes[m]->mName.C_Str();
        out.mesh_names.push_back(*name ? name : "mesh" + std::to_string(m));
    }
    if (out.meshes.empty()) throw InputError(path + ": has no triangles");
    for (size_t i = 0; i < nodes.node.size(); ++i)
        out.nodes.push_back({nodes.node[i]->mName.C_Str(), nodes.parent[i],
                             to_glm(nodes.node[i]->mTransformation)});
    for (const auto& [m, node] : placements(scene, nodes))
        if (mesh_index[m] >= 0) out.placements.push_back({uint32_t(mesh_index[m]), node});
    const std::vector<GltfAnimation> gltf = read_gltf_animations(path);
    for (unsigned a = 0; a < scene.mNumAnimations; ++a)
        if (scene.mAnimations[a])
            out.clips.push_back(scene_clip(*scene.mAnimations[a], a, nodes, gltf, path));
    return out;
}

// Without aiProcess_JoinIdenticalVertices: it joins by one keyframe's positions and could join
// each keyframe differently.
KeyframeSet read_md2(const std::string& path, int frames) {
    Assimp::Importer importer;
    configure(importer);
    KeyframeSet out;
    for (int f = 0; f < frames; ++f) {
        importer.SetPropertyInteger(AI_CONFIG_IMPORT_MD2_KEYFRAME, f);
        Merged frame = bake(read_scene(importer, path, kBaseFlags), path);
        if (f == 0)
            out.first = frame.mesh;
        else if (frame.mesh.indices != out.first.indices ||
                 frame.mesh.rest.size() != out.first.rest.size())
            throw InputError(path + ": keyframe " + std::to_string(f) +
                             " has other triangles than keyframe 0");
        out.shapes.push_back(std::move(frame.mesh.rest));
    }
    return out;
}

}  // namespace dr
