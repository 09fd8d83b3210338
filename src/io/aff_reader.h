#pragma once
// AFF, the Animated File Format of BART (Lext, Assarsson and Moeller, "A benchmark for animated
// ray tracing", 2001): NFF extended with static (`xs`) and keyframed (`x`, `k`) transforms,
// meshes (`m`), animated triangles (`tpa`) and the animation's time span (`a`). The reader keeps
// what the file says, in file order, with no interpretation beyond the format's own: meshes
// keep their node (the innermost open `x`/`xs` block), keyframes keep axis-angle rotations in
// degrees. Converting to a scene is aff_scene.h's job.
//
// What deformray cannot render (cones, spheres, textures, the transmissive part of materials,
// visibility keys, animated lights) is read and dropped, with one warning per kind. Anything
// malformed is an InputError naming file:line and what is wrong.
#include <array>
#include <glm/glm.hpp>
#include <string>
#include <vector>

namespace dr::aff {

struct Location {
    std::string file;
    int line = 0;
    std::string str() const { return file + ":" + std::to_string(line); }
};

// One key of a `transl`, `rot` or `scale` list: for rot, `value` is the axis and `degrees` the
// angle about it; tension, continuity and bias are Kochanek-Bartels parameters.
struct TcbKey {
    float time = 0;
    glm::vec3 value{0};
    float degrees = 0;
    float tension = 0, continuity = 0, bias = 0;
};

// `k NAME { ... }`: the keys of the transform (or the camera) of that name. BART's splines pass
// through keys 1 .. n-2; the first and the last only shape the end tangents, and times outside
// [key 1, key n-2] take the value at the nearer of the two.
struct KeyBlock {
    std::string name;
    Location where;
    std::vector<TcbKey> transl, rot, scale;
};

// An `xs` (static: T * R * S from its scale, axis-angle rotation and translation) or an `x NAME`
// (animated by the KeyBlock of that name) block.
struct Node {
    int32_t parent = -1;  // an earlier node, or -1
    std::string name;     // `x` only; empty for `xs`
    glm::vec3 scale{1}, axis{0, 1, 0}, translate{0};
    float degrees = 0;
    Location where;
    bool animated() const { return !name.empty(); }
    glm::mat4 static_matrix() const;  // xs: translate * rotate * scale
};

// `f` (NFF: colour times Kd and Ks; its ambient is taken as its diffuse colour) or `fm`.
struct Material {
    glm::vec3 ambient{0.8f}, diffuse{0.8f}, specular{0};
};

// Triangles under one node and material: one `m`, or a run of `p`/`pp`/`tt` polygons (fans).
struct Mesh {
    int32_t node = -1;
    Material material;
    std::vector<glm::vec3> positions;
    std::vector<glm::uvec3> triangles;
    bool smooth = false;  // an `m` with normals: shaded with normals averaged at its vertices
    Location where;
};

// `tpa K`: K keys (time, three corners; the file's normals are dropped). Between keys the
// corners move linearly in time (anim/tpa_deformer.h).
struct AnimatedTriangle {
    std::vector<float> times;
    std::vector<std::array<glm::vec3, 3>> corners;
};

// A run of `tpa` triangles under one node and material: one deforming mesh.
struct AnimatedMesh {
    int32_t node = -1;
    Material material;
    std::vector<AnimatedTriangle> triangles;
    Location where;
};

struct PointLight {
    glm::vec3 position{0}, color{1};
};

struct View {
    bool given = false;
    glm::vec3 from{0, 0, 1}, at{0}, up{0, 1, 0};
    float angle = 45, hither = 1;
    int width = 512, height = 512;
};

// `a START END FRAMES`: frames from START to END inclusive (BART's step is (END - START) /
// (FRAMES - 1)).
struct TimeSpan {
    bool given = false;
    float start = 0, end = 0;
    int frames = 1;
};

struct File {
    View view;
    TimeSpan span;
    glm::vec3 background{0}, ambient{1};  // NFF's defaults
    std::vector<PointLight> lights;
    std::vector<Node> nodes;
    std::vector<Mesh> meshes;
    std::vector<AnimatedMesh> animated_meshes;
    std::vector<KeyBlock> keys;         // in file order, names unique
    std::vector<std::string> warnings;  // one per kind of thing ignored
};

// Reads `path` and every file it includes (relative to the including file). Throws InputError.
File read_aff(const std::string& path);

// Where a KeyBlock's channel is defined as BART evaluates it: [key 1, key n-2].
inline float first_used_time(const std::vector<TcbKey>& k) {
    return k[1].time;
}
inline float last_used_time(const std::vector<TcbKey>& k) {
    return k[k.size() - 2].time;
}

}  // namespace dr::aff
