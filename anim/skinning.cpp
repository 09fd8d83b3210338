#include "anim/skinning.h"

#include <algorithm>
#include <glm/gtc/matrix_transform.hpp>
#include <numbers>

namespace dr::anim {

namespace {

glm::vec3 sample(const std::vector<float>& times, const std::vector<glm::vec3>& values, float t) {
    const KeySpan s = find_span(times, t);
    if (s.w == 0.f) return values[s.i];
    return values[s.i] + s.w * (values[s.i + 1] - values[s.i]);
}

glm::quat sample(const std::vector<float>& times, const std::vector<glm::quat>& values, float t) {
    const KeySpan s = find_span(times, t);
    if (s.w == 0.f) return values[s.i];
    return glm::slerp(values[s.i], values[s.i + 1], s.w);
}

glm::mat4 local_transform(const Joint& joint, const Channel* ch, float t) {
    if (!ch || ch->empty()) return joint.rest_local;
    const glm::mat4& r = joint.rest_local;
    const glm::vec3 rest_scale(glm::length(glm::vec3(r[0])), glm::length(glm::vec3(r[1])),
                               glm::length(glm::vec3(r[2])));
    const glm::vec3 p =
        ch->positions.empty() ? glm::vec3(r[3]) : sample(ch->position_times, ch->positions, t);
    const glm::vec3 s = ch->scales.empty() ? rest_scale : sample(ch->scale_times, ch->scales, t);
    glm::quat q;
    if (ch->rotations.empty()) {
        const glm::mat3 rot(glm::vec3(r[0]) / rest_scale.x, glm::vec3(r[1]) / rest_scale.y,
                            glm::vec3(r[2]) / rest_scale.z);
        q = glm::quat_cast(rot);
    } else {
        q = sample(ch->rotation_times, ch->rotations, t);
    }
    return glm::translate(glm::mat4(1), p) * glm::mat4_cast(glm::normalize(q)) *
           glm::scale(glm::mat4(1), s);
}

class Skinning final : public Deformer {
  public:
    Skinning(std::shared_ptr<const Skin> skin, int clip, const Playback& playback,
             std::vector<glm::vec3> rest)
        : skin_(std::move(skin)), clip_(clip), playback_(playback), rest_(std::move(rest)) {}

    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        const Clip& clip = skin_->clips[size_t(clip_)];
        const std::vector<glm::mat4> m = pose(*skin_, clip, playback_.clip_time(t, clip.duration));
        parallel_for_index(points.size(), [&](size_t b, size_t e) {
            for (size_t i = b; i < e; ++i) {
                const VertexWeights& w = skin_->weights[i];
                const glm::mat4 blend = w.weight.x * m[w.joint.x] + w.weight.y * m[w.joint.y] +
                                        w.weight.z * m[w.joint.z] + w.weight.w * m[w.joint.w];
                points[i] = glm::vec3(blend * glm::vec4(rest_[i], 1.f));
            }
        });
    }

  private:
    std::shared_ptr<const Skin> skin_;
    int clip_;
    Playback playback_;
    std::vector<glm::vec3> rest_;
};

}  // namespace

std::vector<glm::mat4> pose(const Skin& skin, const Clip& clip, float clip_time) {
    std::vector<glm::mat4> global(skin.joints.size());
    for (size_t j = 0; j < skin.joints.size(); ++j) {
        const Joint& joint = skin.joints[j];
        const Channel* ch = j < clip.channels.size() ? &clip.channels[j] : nullptr;
        const glm::mat4 local = local_transform(joint, ch, clip_time);
        global[j] = joint.parent >= 0 ? global[size_t(joint.parent)] * local : local;
    }
    for (size_t j = 0; j < skin.joints.size(); ++j)
        global[j] = global[j] * skin.joints[j].inverse_bind;
    return global;
}

VertexWeights normalized_weights(std::vector<std::pair<uint32_t, float>> influences,
                                 uint32_t fallback_joint) {
    std::sort(influences.begin(), influences.end(), [](const auto& a, const auto& b) {
        return a.second > b.second || (a.second == b.second && a.first < b.first);
    });
    VertexWeights w;
    float sum = 0.f;
    for (size_t k = 0; k < std::min<size_t>(4, influences.size()); ++k) {
        if (!(influences[k].second > 0.f)) break;
        w.joint[int(k)] = influences[k].first;
        w.weight[int(k)] = influences[k].second;
        sum += influences[k].second;
    }
    if (sum <= 0.f) return {glm::uvec4(fallback_joint, 0, 0, 0), glm::vec4(1, 0, 0, 0)};
    w.weight /= sum;
    return w;
}

std::unique_ptr<Deformer> make_skinning(std::shared_ptr<const Skin> skin, int clip,
                                        const Playback& playback,
                                        std::vector<glm::vec3> rest_positions) {
    return std::make_unique<Skinning>(std::move(skin), clip, playback, std::move(rest_positions));
}

Skin make_chain_rig(const TriangleMesh& mesh, const ChainRigParams& p) {
    const RestInfo rest = measure_rest(mesh.rest);
    const glm::vec3 e = rest.extent();
    const int a = (e.x >= e.y && e.x >= e.z) ? 0 : (e.y >= e.z ? 1 : 2);
    int b = p.bend_axis;
    if (b < 0 || b == a) b = e[(a + 1) % 3] >= e[(a + 2) % 3] ? (a + 1) % 3 : (a + 2) % 3;
    glm::vec3 axis_a(0), axis_b(0);
    axis_a[a] = 1.f;
    axis_b[b] = 1.f;
    const glm::vec3 hinge = glm::cross(axis_a, axis_b);
    const int n = std::max(1, p.bones);
    const float step = e[a] / float(n);

    Skin skin;
    glm::vec3 start = rest.center();
    start[a] = rest.min[a];
    glm::mat4 global(1);
    for (int k = 0; k < n; ++k) {
        Joint j;
        j.name = "chain" + std::to_string(k);
        j.parent = k - 1;
        j.rest_local = glm::translate(glm::mat4(1), k == 0 ? start : axis_a * step);
        global = k == 0 ? j.rest_local : global * j.rest_local;
        j.inverse_bind = glm::inverse(global);
        skin.joints.push_back(j);
    }
    Clip clip;
    clip.name = "bend";
    const float period = p.frequency > 0.f ? 1.f / p.frequency : 1.f;
    clip.duration = period;
    constexpr int kKeys = 33;
    const float tau = 2.f * std::numbers::pi_v<float>;
    for (int k = 0; k < n; ++k) {
        Channel ch;
        ch.position_times = {0.f};
        ch.positions = {glm::vec3(skin.joints[size_t(k)].rest_local[3])};
        for (int i = 0; i < kKeys; ++i) {
            const float t = period * float(i) / float(kKeys - 1);
            const float angle = p.amplitude * std::sin(tau * (t / period - float(k) / float(n)));
            ch.rotation_times.push_back(t);
            ch.rotations.push_back(glm::angleAxis(angle, hinge));
        }
        clip.channels.push_back(std::move(ch));
    }
    skin.clips.push_back(std::move(clip));
    skin.weights.reserve(mesh.vertex_count());
    for (const glm::vec3& v : mesh.rest) {
        // Position in joint units, measured from the middle of the first segment.
        const float s =
            step > 0.f ? std::clamp((v[a] - rest.min[a]) / step - 0.5f, 0.f, float(n - 1)) : 0.f;
        const uint32_t j0 = uint32_t(std::floor(s));
        const uint32_t j1 = std::min<uint32_t>(j0 + 1, uint32_t(n - 1));
        const float f = s - float(j0);
        const float w1 = f * f * (3.f - 2.f * f);
        skin.weights.push_back(normalized_weights({{j0, 1.f - w1}, {j1, w1}}, j0));
    }
    return skin;
}

}  // namespace dr::anim
