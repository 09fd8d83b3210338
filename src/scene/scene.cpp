#include "scene/scene.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace dr {

void set_transform(Instance& inst, const glm::mat4& to_world) {
    inst.to_world = to_world;
    inst.to_object = glm::inverse(to_world);
    inst.normal_to_world = glm::transpose(glm::mat3(inst.to_object));
}

std::vector<glm::mat4> node_worlds(const std::vector<TransformNode>& nodes, float t) {
    std::vector<glm::mat4> world(nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i) {
        const TransformNode& n = nodes[i];
        const glm::mat4 local = n.motion ? n.motion->at(t) : n.local;
        world[i] = n.parent >= 0 ? world[size_t(n.parent)] * local : local;
    }
    return world;
}

CameraSpec camera_at(const Scene& scene, const std::vector<glm::mat4>& worlds, float t) {
    const CameraMotion& m = scene.camera_motion;
    if (!m.moves()) return scene.camera;
    CameraSpec c = m.base;
    if (!m.from.empty()) c.from = m.from.at(t);
    if (!m.at.empty()) c.at = m.at.at(t);
    if (!m.up.empty()) c.up = m.up.at(t);
    if (!m.fov.empty()) c.fov_degrees = m.fov.at(t);
    if (m.rig_node < 0 && !m.rig) return c;
    const glm::mat4 r = m.rig_node >= 0 ? worlds[size_t(m.rig_node)] : m.rig->at(t);
    c.from = glm::vec3(r * glm::vec4(c.from, 1.f));
    c.at = glm::vec3(r * glm::vec4(c.at, 1.f));
    c.up = glm::mat3(r) * c.up;
    return c;
}

void pose_scene(Scene& scene, float t) {
    const std::vector<glm::mat4> worlds = node_worlds(scene.nodes, t);
    for (Instance& inst : scene.instances)
        if (inst.node >= 0) set_transform(inst, worlds[size_t(inst.node)]);
    scene.camera = camera_at(scene, worlds, t);
    for (const LightMotion& m : scene.light_motions) {
        Light& l = scene.lights[m.light];
        if (!m.direction.empty()) {
            const glm::vec3 d = m.direction.at(t);
            if (glm::length(d) > 0) l.direction = glm::normalize(d);
        }
        if (!m.position.empty()) l.position = m.position.at(t);
    }
}

void prepare_mesh_object(MeshObject& obj) {
    const TriangleMesh& m = obj.mesh;
    obj.rest_info = anim::measure_rest(m.rest);
    if (!obj.smooth) {
        obj.normals.resize(m.triangle_count());
        return;
    }
    VertexFaces& vf = obj.vertex_faces;
    vf.start.assign(m.vertex_count() + 1, 0);
    for (const glm::uvec3& t : m.indices)
        for (int k = 0; k < 3; ++k) ++vf.start[t[k] + 1];
    for (size_t v = 0; v < m.vertex_count(); ++v) vf.start[v + 1] += vf.start[v];
    vf.faces.resize(vf.start.back());
    std::vector<uint32_t> fill(vf.start.begin(), vf.start.end() - 1);
    for (uint32_t f = 0; f < m.triangle_count(); ++f)
        for (int k = 0; k < 3; ++k) vf.faces[fill[m.indices[f][k]]++] = f;
    obj.normals.resize(m.vertex_count());
}

static glm::vec3 face_cross(const TriangleMesh& m, std::span<const glm::vec3> p, uint32_t f) {
    const glm::uvec3 t = m.indices[f];
    return glm::cross(p[t.y] - p[t.x], p[t.z] - p[t.x]);
}

static glm::vec3 safe_normalize(glm::vec3 n) {
    const float len = glm::length(n);
    return len > 0.f ? n / len : glm::vec3(0, 1, 0);
}

void update_normals(MeshObject& obj) {
    compute_normals(obj, obj.mesh.current, obj.normals);
}

void compute_normals(const MeshObject& obj, std::span<const glm::vec3> p,
                     std::vector<glm::vec3>& out) {
    const TriangleMesh& m = obj.mesh;
    const size_t n = obj.normals.size();
    out.resize(n);
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, n, 2048), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t i = r.begin(); i < r.end(); ++i) {
                if (!obj.smooth) {
                    out[i] = safe_normalize(face_cross(m, p, uint32_t(i)));
                    continue;
                }
                glm::vec3 sum(0);
                for (uint32_t k = obj.vertex_faces.start[i]; k < obj.vertex_faces.start[i + 1]; ++k)
                    sum += face_cross(m, p, obj.vertex_faces.faces[k]);
                out[i] = safe_normalize(sum);
            }
        });
}

}  // namespace dr
