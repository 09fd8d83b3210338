#include "anim/procedural.h"

#include <cmath>
#include <glm/gtc/noise.hpp>
#include <glm/gtc/quaternion.hpp>
#include <numbers>

#include "base/hash.h"

namespace dr::anim {

namespace {

constexpr float kTau = 2.f * std::numbers::pi_v<float>;

// The oscillation shared by twist, bend and taper: sin(2*pi*f*t), or a constant 1 for f = 0.
float oscillation(float frequency, float t) {
    return frequency == 0.f ? 1.f : std::sin(kTau * frequency * t);
}

template <class PerPoint>
void for_each_point(std::span<glm::vec3> points, PerPoint&& f) {
    parallel_for_index(points.size(), [&](size_t b, size_t e) {
        for (size_t i = b; i < e; ++i) f(points[i]);
    });
}

class Wave final : public Deformer {
  public:
    explicit Wave(const WaveParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        if (p_.amplitude == 0.f) return;
        const float k = kTau / p_.wavelength, phase = p_.speed * t;
        for_each_point(points, [&](glm::vec3& q) {
            q[p_.displace] += p_.amplitude * std::sin(k * (q[p_.along] - phase));
        });
    }

  private:
    WaveParams p_;
};

class Twist final : public Deformer {
  public:
    explicit Twist(const TwistParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        const float rate = p_.rate * oscillation(p_.frequency, t);
        if (rate == 0.f) return;
        const glm::vec3 c = rest.center();
        const int a = p_.axis, u = (a + 1) % 3, v = (a + 2) % 3;
        for_each_point(points, [&](glm::vec3& q) {
            const float angle = rate * (q[a] - c[a]);
            const float cs = std::cos(angle), sn = std::sin(angle);
            const float du = q[u] - c[u], dv = q[v] - c[v];
            q[u] = c[u] + cs * du - sn * dv;
            q[v] = c[v] + sn * du + cs * dv;
        });
    }

  private:
    TwistParams p_;
};

class Bend final : public Deformer {
  public:
    explicit Bend(const BendParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        const float length = rest.extent()[p_.along];
        const float curvature =
            length > 0.f ? p_.angle * oscillation(p_.frequency, t) / length : 0.f;
        if (std::abs(curvature) < 1e-12f) return;
        const float r = 1.f / curvature;
        const glm::vec3 c = rest.center();
        const int a = p_.along, b = p_.toward;
        // The along axis becomes an arc of radius r about (a = 0, b = r) in the (a, b) plane; a
        // point's distance from the arc's centre and its arc length are kept.
        for_each_point(points, [&](glm::vec3& q) {
            const float x = q[a] - c[a], y = q[b] - c[b];
            const float theta = x * curvature;
            q[a] = c[a] + (r - y) * std::sin(theta);
            q[b] = c[b] + r - (r - y) * std::cos(theta);
        });
    }

  private:
    BendParams p_;
};

class Taper final : public Deformer {
  public:
    explicit Taper(const TaperParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        const float length = rest.extent()[p_.axis];
        const float amount = p_.amount * oscillation(p_.frequency, t);
        if (amount == 0.f || length <= 0.f) return;
        const glm::vec3 c = rest.center();
        const int a = p_.axis, u = (a + 1) % 3, v = (a + 2) % 3;
        for_each_point(points, [&](glm::vec3& q) {
            const float s = 1.f + amount * (q[a] - c[a]) / length;
            q[u] = c[u] + s * (q[u] - c[u]);
            q[v] = c[v] + s * (q[v] - c[v]);
        });
    }

  private:
    TaperParams p_;
};

class Pulse final : public Deformer {
  public:
    explicit Pulse(const PulseParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        const float s = p_.amount * std::sin(kTau * p_.frequency * t);
        if (s == 0.f) return;
        const glm::vec3 c = rest.center();
        for_each_point(points, [&](glm::vec3& q) { q = c + (1.f + s) * (q - c); });
    }

  private:
    PulseParams p_;
};

class Noise final : public Deformer {
  public:
    explicit Noise(const NoiseParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        if (p_.amplitude == 0.f) return;
        const float w = t * p_.speed;
        // Three decorrelated noise fields, one per coordinate, by offsetting the lookup.
        const glm::vec3 offsets[3] = {{0, 0, 0}, {31.4f, 17.7f, 5.3f}, {-12.9f, 47.1f, 23.5f}};
        for_each_point(points, [&](glm::vec3& q) {
            const glm::vec3 s = q * p_.frequency;
            glm::vec3 d;
            for (int k = 0; k < 3; ++k) d[k] = glm::simplex(glm::vec4(s + offsets[k], w));
            q += p_.amplitude * d;
        });
    }

  private:
    NoiseParams p_;
};

class Explode final : public Deformer {
  public:
    Explode(const ExplodeParams& p, const TriangleMesh& mesh) : p_(p), triangles_(mesh.indices) {}
    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        const float tau = std::max(0.f, t - p_.start);
        if (tau == 0.f || (p_.speed == 0.f && p_.spin == 0.f && p_.gravity == 0.f)) return;
        parallel_for_index(triangles_.size(), [&](size_t b, size_t e) {
            for (size_t f = b; f < e; ++f) move_triangle(points, uint32_t(f), tau);
        });
    }

  private:
    void move_triangle(std::span<glm::vec3> points, uint32_t f, float tau) const {
        const glm::uvec3 tri = triangles_[f];
        glm::vec3& a = points[tri.x];
        glm::vec3& b = points[tri.y];
        glm::vec3& c = points[tri.z];
        const glm::vec3 centroid = (a + b + c) / 3.f;
        const glm::vec3 n = glm::cross(b - a, c - a);
        const float len = glm::length(n);
        const glm::vec3 normal = len > 0.f ? n / len : glm::vec3(0, 1, 0);
        const uint32_t h = hash32(f ^ hash32(p_.seed));
        const float speed = p_.speed * (0.5f + hash_unit(h));
        glm::vec3 axis(hash_unit(hash32(h + 1)) - 0.5f, hash_unit(hash32(h + 2)) - 0.5f,
                       hash_unit(hash32(h + 3)) - 0.5f);
        axis = glm::length(axis) > 1e-6f ? glm::normalize(axis) : glm::vec3(0, 1, 0);
        const glm::quat spin = glm::angleAxis(p_.spin * tau, axis);
        const glm::vec3 moved =
            centroid + normal * (speed * tau) + glm::vec3(0, -0.5f * p_.gravity * tau * tau, 0);
        a = moved + spin * (a - centroid);
        b = moved + spin * (b - centroid);
        c = moved + spin * (c - centroid);
    }

    ExplodeParams p_;
    std::vector<glm::uvec3> triangles_;
};

}  // namespace

std::unique_ptr<Deformer> make_wave(const WaveParams& p) {
    return std::make_unique<Wave>(p);
}
std::unique_ptr<Deformer> make_twist(const TwistParams& p) {
    return std::make_unique<Twist>(p);
}
std::unique_ptr<Deformer> make_bend(const BendParams& p) {
    return std::make_unique<Bend>(p);
}
std::unique_ptr<Deformer> make_taper(const TaperParams& p) {
    return std::make_unique<Taper>(p);
}
std::unique_ptr<Deformer> make_pulse(const PulseParams& p) {
    return std::make_unique<Pulse>(p);
}
std::unique_ptr<Deformer> make_noise(const NoiseParams& p) {
    return std::make_unique<Noise>(p);
}
std::unique_ptr<Deformer> make_explode(const ExplodeParams& p, const TriangleMesh& mesh) {
    return std::make_unique<Explode>(p, mesh);
}

TriangleMesh unweld(const TriangleMesh& mesh) {
    TriangleMesh out;
    out.indices.reserve(mesh.triangle_count());
    out.rest.reserve(mesh.triangle_count() * 3);
    for (const glm::uvec3& t : mesh.indices) {
        const uint32_t base = uint32_t(out.rest.size());
        for (int k = 0; k < 3; ++k) out.rest.push_back(mesh.rest[t[k]]);
        out.indices.emplace_back(base, base + 1, base + 2);
    }
    out.current = out.rest;
    return out;
}

}  // namespace dr::anim
