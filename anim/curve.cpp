#include "anim/curve.h"

#include <algorithm>
#include <cmath>

namespace dr::anim {

namespace {

// The arithmetic a curve needs of its values. Sums are written a + w (b - a) where a blend can
// be one, so that equal keys give exactly their value.
template <class T>
T sub(const T& a, const T& b) {
    return a - b;
}
template <class T>
T add_scaled(const T& a, const T& b, float w) {
    return a + w * b;
}
template <class T>
T scaled(const T& a, float w) {
    return w * a;
}

std::vector<float> sub(const std::vector<float>& a, const std::vector<float>& b) {
    std::vector<float> r(a.size());
    for (size_t k = 0; k < r.size(); ++k) r[k] = a[k] - (k < b.size() ? b[k] : 0.f);
    return r;
}
std::vector<float> add_scaled(const std::vector<float>& a, const std::vector<float>& b, float w) {
    std::vector<float> r(a);
    for (size_t k = 0; k < r.size() && k < b.size(); ++k) r[k] = a[k] + w * b[k];
    return r;
}
std::vector<float> scaled(const std::vector<float>& a, float w) {
    std::vector<float> r(a);
    for (float& x : r) x *= w;
    return r;
}

// The Hermite segment from p0 to p1 with tangents m0, m1 per unit of s in [0, 1], written with
// h00 = 1 - h01 so that p0 == p1 with zero tangents gives p0 exactly.
template <class T>
T hermite(const T& p0, const T& p1, const T& m0, const T& m1, float s) {
    const float s2 = s * s, s3 = s2 * s;
    const float h01 = -2 * s3 + 3 * s2, h10 = s3 - 2 * s2 + s, h11 = s3 - s2;
    return add_scaled(add_scaled(add_scaled(p0, sub(p1, p0), h01), m0, h10), m1, h11);
}

// Where t falls: keys i and j = i + 1 with times[i] <= t < times[j], s its fraction of the
// segment and h the segment's length (never zero); or a single key to hold (j == i).
struct Segment {
    size_t i = 0, j = 0;
    float s = 0, h = 0;
};

Segment find_segment(const std::vector<float>& times, float t) {
    const size_t n = times.size();
    const size_t hi = size_t(std::upper_bound(times.begin(), times.end(), t) - times.begin());
    if (hi == 0) return {0, 0, 0, 0};
    if (hi == n) return {n - 1, n - 1, 0, 0};
    const float h = times[hi] - times[hi - 1];
    return {hi - 1, hi, (t - times[hi - 1]) / h, h};
}

// The neighbours of segment (i, j) that a spline's tangents use: the previous key of i and the
// next of j, unless a jump (an equal time) or the end of the keys is there.
bool has_prev(const std::vector<float>& times, size_t i) {
    return i > 0 && times[i - 1] < times[i];
}
bool has_next(const std::vector<float>& times, size_t j) {
    return j + 1 < times.size() && times[j + 1] > times[j];
}

// Kochanek-Bartels weights of the differences before and after a key, in the uniform form:
// outgoing d = (1-t)(1+b)(1+c)/2 (p - prev) + (1-t)(1-b)(1-c)/2 (next - p), incoming with the
// continuity's sign swapped. Non-uniform key spacing is handled as Kochanek and Bartels do, by
// scaling the outgoing tangent by 2 h_out / (h_in + h_out) and the incoming one by
// 2 h_in / (h_in + h_out), where h_in and h_out are the lengths of the segments before and after
// the key; tangents are then per unit of the segment's own parameter.
struct KbWeights {
    float before = 0, after = 0;
};
KbWeights kb_out(const Tcb& k, float h_in, float h_out) {
    const float a = (1 - k.tension) * 0.5f, adj = 2 * h_out / (h_in + h_out);
    return {a * (1 + k.bias) * (1 + k.continuity) * adj,
            a * (1 - k.bias) * (1 - k.continuity) * adj};
}
KbWeights kb_in(const Tcb& k, float h_in, float h_out) {
    const float a = (1 - k.tension) * 0.5f, adj = 2 * h_in / (h_in + h_out);
    return {a * (1 + k.bias) * (1 - k.continuity) * adj,
            a * (1 - k.bias) * (1 + k.continuity) * adj};
}

Tcb tcb_of(const std::vector<Tcb>& tcb, Interpolation interp, size_t k) {
    if (interp != Interpolation::kochanek_bartels || k >= tcb.size()) return {};
    return tcb[k];
}

// The differences around segment (i, j) and the lengths of their intervals; a missing neighbour
// repeats the segment, so two keys alone give a straight segment (the slerp for rotations).
template <class D>
struct Around {
    D before, seg, after;
    float h_before, h, h_after;
};

template <class T>
T spline_at(const Keys<T>& k, const Segment& g) {
    const std::vector<T>& p = k.values;
    Around<T> a{{}, sub(p[g.j], p[g.i]), {}, g.h, g.h, g.h};
    a.before = a.seg;
    a.after = a.seg;
    if (has_prev(k.times, g.i)) {
        a.before = sub(p[g.i], p[g.i - 1]);
        a.h_before = k.times[g.i] - k.times[g.i - 1];
    }
    if (has_next(k.times, g.j)) {
        a.after = sub(p[g.j + 1], p[g.j]);
        a.h_after = k.times[g.j + 1] - k.times[g.j];
    }
    const KbWeights wo = kb_out(tcb_of(k.tcb, k.interpolation, g.i), a.h_before, a.h);
    const KbWeights wi = kb_in(tcb_of(k.tcb, k.interpolation, g.j), a.h, a.h_after);
    const T m0 = add_scaled(scaled(a.before, wo.before), a.seg, wo.after);
    const T m1 = add_scaled(scaled(a.seg, wi.before), a.after, wi.after);
    return hermite(p[g.i], p[g.j], m0, m1, g.s);
}

// Quaternion logarithm and exponential of half-angle vectors: exp(log(q)) = q for unit q.
glm::vec3 quat_log(const glm::quat& q) {
    const glm::vec3 v(q.x, q.y, q.z);
    const float len = glm::length(v);
    if (len < 1e-12f) return v;
    return v * (std::atan2(len, q.w) / len);
}
glm::quat quat_exp(const glm::vec3& u) {
    const float a = glm::length(u);
    if (a < 1e-12f) return glm::normalize(glm::quat(1.f, u.x, u.y, u.z));
    const glm::vec3 v = u * (std::sin(a) / a);
    return glm::quat(std::cos(a), v.x, v.y, v.z);
}
glm::quat align(const glm::quat& q, const glm::quat& ref) {
    return glm::dot(q, ref) < 0 ? -q : q;
}

// Slerp without choosing the short arc: the spline's controls are already in one hemisphere.
glm::quat slerp_direct(const glm::quat& a, const glm::quat& b, float s) {
    const float d = glm::dot(a, b);
    if (d > 0.9995f) return glm::normalize(a + (b - a) * s);
    const float theta = std::acos(std::clamp(d, -1.f, 1.f)), st = std::sin(theta);
    return a * (std::sin((1 - s) * theta) / st) + b * (std::sin(s * theta) / st);
}

glm::quat rotation_spline_at(const RotationKeys& k, const Segment& g) {
    const glm::quat qi = k.values[g.i], qj = align(k.values[g.j], qi);
    // Differences in the right-multiplied frame: q_next = q * exp(d).
    const glm::vec3 seg = quat_log(glm::conjugate(qi) * qj);
    Around<glm::vec3> a{seg, seg, seg, g.h, g.h, g.h};
    if (has_prev(k.times, g.i)) {
        a.before = quat_log(glm::conjugate(align(k.values[g.i - 1], qi)) * qi);
        a.h_before = k.times[g.i] - k.times[g.i - 1];
    }
    if (has_next(k.times, g.j)) {
        a.after = quat_log(glm::conjugate(qj) * align(k.values[g.j + 1], qj));
        a.h_after = k.times[g.j + 1] - k.times[g.j];
    }
    const KbWeights wo = kb_out(tcb_of(k.tcb, k.interpolation, g.i), a.h_before, a.h);
    const KbWeights wi = kb_in(tcb_of(k.tcb, k.interpolation, g.j), a.h, a.h_after);
    const glm::vec3 m0 = wo.before * a.before + wo.after * a.seg;
    const glm::vec3 m1 = wi.before * a.seg + wi.after * a.after;
    // The cubic Bezier with controls at a third of each tangent, by de Casteljau's slerps.
    const glm::quat c1 = qi * quat_exp(m0 / 3.f), c2 = qj * quat_exp(-m1 / 3.f);
    const float s = g.s;
    const glm::quat a1 = slerp_direct(qi, c1, s), a2 = slerp_direct(c1, c2, s),
                    a3 = slerp_direct(c2, qj, s);
    const glm::quat b1 = slerp_direct(a1, a2, s), b2 = slerp_direct(a2, a3, s);
    return glm::normalize(slerp_direct(b1, b2, s));
}

glm::vec4 as_vec4(const glm::quat& q) {
    return {q.x, q.y, q.z, q.w};
}

// A cubic spline's tangent of key k; zero where none was given.
template <class T>
T tangent(const std::vector<T>& tangents, size_t k) {
    return k < tangents.size() ? tangents[k] : T{};
}
glm::quat tangent(const std::vector<glm::quat>& tangents, size_t k) {
    return k < tangents.size() ? tangents[k] : glm::quat(0, 0, 0, 0);
}

}  // namespace

glm::quat slerp_shortest(glm::quat a, glm::quat b, float s) {
    return slerp_direct(a, align(b, a), s);
}

template <class T>
T Keys<T>::at(float t) const {
    if (times.empty()) return T{};
    const Segment g = find_segment(times, t);
    if (g.i == g.j || interpolation == Interpolation::step) return values[g.i];
    switch (interpolation) {
        case Interpolation::linear:
            return add_scaled(values[g.i], sub(values[g.j], values[g.i]), g.s);
        case Interpolation::cubic_spline:
            return hermite(values[g.i], values[g.j], scaled(tangent(out_tangents, g.i), g.h),
                           scaled(tangent(in_tangents, g.j), g.h), g.s);
        default:
            return spline_at(*this, g);
    }
}

template struct Keys<float>;
template struct Keys<glm::vec3>;
template struct Keys<std::vector<float>>;

glm::quat RotationKeys::at(float t) const {
    if (times.empty()) return glm::quat(1, 0, 0, 0);
    const Segment g = find_segment(times, t);
    if (g.i == g.j || interpolation == Interpolation::step) return values[g.i];
    switch (interpolation) {
        case Interpolation::linear:
            return slerp_shortest(values[g.i], values[g.j], g.s);
        case Interpolation::cubic_spline: {
            const glm::vec4 v = hermite(as_vec4(values[g.i]), as_vec4(values[g.j]),
                                        g.h * as_vec4(tangent(out_tangents, g.i)),
                                        g.h * as_vec4(tangent(in_tangents, g.j)), g.s);
            const glm::vec4 u = glm::normalize(v);
            return glm::quat(u.w, u.x, u.y, u.z);
        }
        default:
            return rotation_spline_at(*this, g);
    }
}

}  // namespace dr::anim
