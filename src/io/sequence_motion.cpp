#include "io/sequence_motion.h"

#include <cmath>
#include <glm/gtc/matrix_transform.hpp>
#include <optional>

namespace dr {

namespace {

// Key times are kept as float seconds; beyond this their differences lose the frames.
constexpr double kMaxKeyTime = 1e7;

[[noreturn]] void fail_at(const Fields& f, const toml::node& n, const std::string& name,
                          const std::string& what) {
    throw InputError(location(f.file(), n.source()) + ": " + name + ": " + what);
}

std::optional<double> number_of(const toml::node& n) {
    if (!(n.is_integer() || n.is_floating_point())) return std::nullopt;
    const std::optional<double> v = n.value<double>();
    if (!v || !std::isfinite(*v)) return std::nullopt;
    return v;
}

std::optional<glm::vec3> vec3_of(const toml::node& n) {
    const toml::array* a = n.as_array();
    if (!a || a->size() != 3) return std::nullopt;
    glm::vec3 v;
    for (int i = 0; i < 3; ++i) {
        const std::optional<double> x = number_of((*a)[size_t(i)]);
        if (!x) return std::nullopt;
        v[i] = float(*x);
    }
    return v;
}

anim::Interpolation parse_interpolation(Fields& k) {
    const std::string s = k.string("interpolation", "linear");
    if (s == "linear") return anim::Interpolation::linear;
    if (s == "step") return anim::Interpolation::step;
    if (s == "catmull_rom") return anim::Interpolation::catmull_rom;
    if (s == "kochanek_bartels") return anim::Interpolation::kochanek_bartels;
    k.fail("interpolation", "unknown interpolation '" + s +
                                "' (expected \"linear\", \"step\", \"catmull_rom\" or "
                                "\"kochanek_bartels\")");
}

std::optional<anim::Tcb> tcb_of(const toml::node& n) {
    const std::optional<glm::vec3> v = vec3_of(n);
    if (!v || glm::any(glm::greaterThan(glm::abs(*v), glm::vec3(1)))) return std::nullopt;
    return anim::Tcb{v->x, v->y, v->z};
}

// `tcb = [t, c, b]` for every key, or one such triple per key.
std::vector<anim::Tcb> read_tcb(Fields& k, size_t key_count) {
    const toml::node* n = k.node("tcb");
    if (!n) return {};
    const char* shape =
        "expected [tension, continuity, bias] (each from -1 to 1) or one such "
        "triple per key";
    if (const std::optional<anim::Tcb> all = tcb_of(*n))
        return std::vector<anim::Tcb>(key_count, *all);
    const toml::array* a = n->as_array();
    if (!a || a->size() != key_count) k.fail("tcb", shape);
    std::vector<anim::Tcb> out;
    for (const toml::node& e : *a) {
        const std::optional<anim::Tcb> t = tcb_of(e);
        if (!t) k.fail("tcb", shape);
        out.push_back(*t);
    }
    return out;
}

// The parts every keyed value shares; values are left as nodes for the caller's shape.
struct KeyTable {
    anim::Interpolation interpolation = anim::Interpolation::linear;
    std::vector<float> times;
    std::vector<const toml::node*> values;
    std::vector<anim::Tcb> tcb;
    std::string name;  // the keys' dotted name, e.g. camera.from.keys
};

KeyTable read_key_table(Fields& f, const std::string& key, const TimeBase& tb,
                        const std::string& shape) {
    Fields k = f.table(key);
    KeyTable out;
    out.name = k.name("keys");
    const std::string unit = k.string("unit", "seconds");
    if (unit != "seconds" && unit != "frames")
        k.fail("unit", "expected \"seconds\" or \"frames\", got '" + unit + "'");
    out.interpolation = parse_interpolation(k);
    const toml::array* keys = k.node("keys")->as_array();
    if (!keys) k.fail("keys", "expected an array of [time, " + shape + "] pairs");
    if (keys->empty()) k.fail("keys", "needs at least one key");
    for (size_t i = 0; i < keys->size(); ++i) {
        const toml::node& e = (*keys)[i];
        const std::string name = out.name + "[" + std::to_string(i) + "]";
        const toml::array* pair = e.as_array();
        const std::optional<double> when =
            pair && pair->size() == 2 ? number_of((*pair)[0]) : std::nullopt;
        if (!when) fail_at(f, e, name, "expected [time, " + shape + "]");
        const double seconds = unit == "frames" ? (*when - tb.first_frame) / tb.fps : *when;
        if (std::abs(seconds) > kMaxKeyTime)
            fail_at(f, e, name, "key time " + std::to_string(*when) + " is out of range");
        const float t = float(seconds);
        if (!out.times.empty() && t < out.times.back())
            fail_at(f, e, name,
                    "key time " + std::to_string(*when) +
                        " is before the previous key's (keys must be in time order)");
        out.times.push_back(t);
        out.values.push_back(&(*pair)[1]);
    }
    out.tcb = read_tcb(k, keys->size());
    if (!out.tcb.empty() && out.interpolation != anim::Interpolation::kochanek_bartels)
        k.fail("tcb", "applies only to interpolation = \"kochanek_bartels\"");
    k.finish();
    return out;
}

template <class T, class Convert>
anim::Keys<T> convert_keys(const Fields& f, const KeyTable& kt, const std::string& shape,
                           const Convert& convert) {
    anim::Keys<T> k;
    k.interpolation = kt.interpolation;
    k.times = kt.times;
    k.tcb = kt.tcb;
    for (size_t i = 0; i < kt.values.size(); ++i) {
        const std::optional<T> v = convert(*kt.values[i]);
        if (!v)
            fail_at(f, *kt.values[i], kt.name + "[" + std::to_string(i) + "]",
                    "expected [time, " + shape + "]");
        k.values.push_back(*v);
    }
    return k;
}

// Points are rotated about x, then y, then z.
glm::quat euler_quat(const glm::vec3& a) {
    return glm::angleAxis(a.z, glm::vec3(0, 0, 1)) * glm::angleAxis(a.y, glm::vec3(0, 1, 0)) *
           glm::angleAxis(a.x, glm::vec3(1, 0, 0));
}

// A rotation key: Euler angles [x, y, z] or { axis = [x, y, z], angle = radians }.
std::optional<glm::quat> rotation_of(const toml::node& n) {
    if (const std::optional<glm::vec3> e = vec3_of(n)) return euler_quat(*e);
    const toml::table* t = n.as_table();
    if (!t || t->size() != 2 || !t->contains("axis") || !t->contains("angle")) return std::nullopt;
    const std::optional<glm::vec3> axis = vec3_of(*t->get("axis"));
    const std::optional<double> angle = number_of(*t->get("angle"));
    if (!axis || !angle || glm::length(*axis) == 0) return std::nullopt;
    return glm::angleAxis(float(*angle), glm::normalize(*axis));
}

std::optional<glm::vec3> scale_of(const toml::node& n) {
    std::optional<glm::vec3> s = vec3_of(n);
    if (!s)
        if (const std::optional<double> u = number_of(n)) s = glm::vec3(float(*u));
    if (s && (s->x == 0 || s->y == 0 || s->z == 0)) return std::nullopt;
    return s;
}

anim::RotationKeys read_rotation_keys(Fields& f, const std::string& key, const TimeBase& tb) {
    const std::string shape = "[x, y, z] angles or { axis, angle }";
    const KeyTable kt = read_key_table(f, key, tb, shape);
    const anim::Keys<glm::quat> q = convert_keys<glm::quat>(f, kt, shape, rotation_of);
    anim::RotationKeys r;
    r.interpolation = q.interpolation;
    r.times = q.times;
    r.values = q.values;
    r.tcb = q.tcb;
    return r;
}

template <class T>
anim::Keys<T> constant(const T& v) {
    anim::Keys<T> k;
    k.times = {0.f};
    k.values = {v};
    return k;
}

glm::vec3 static_angles(Fields& f) {
    if (!f.has("rotate")) return glm::vec3(0);
    if (f.raw().get("rotate")->is_array()) return f.vec3("rotate", glm::vec3(0));
    Fields r = f.table("rotate");
    const glm::vec3 a(float(r.number("x", 0, -kBig, kBig)), float(r.number("y", 0, -kBig, kBig)),
                      float(r.number("z", 0, -kBig, kBig)));
    r.finish();
    return a;
}

glm::vec3 static_scale(Fields& f) {
    if (!f.has("scale")) return glm::vec3(1);
    const glm::vec3 s = f.raw().get("scale")->is_array()
                            ? f.vec3("scale", glm::vec3(1))
                            : glm::vec3(float(f.number("scale", 1, -kBig, kBig)));
    if (s.x == 0 || s.y == 0 || s.z == 0) f.fail("scale", "must not be zero");
    return s;
}

glm::mat4 static_transform(Fields& f) {
    glm::mat4 m = glm::translate(glm::mat4(1), f.vec3("translate", glm::vec3(0)));
    const glm::vec3 angles = static_angles(f);
    m = glm::rotate(m, angles.z, glm::vec3(0, 0, 1));
    m = glm::rotate(m, angles.y, glm::vec3(0, 1, 0));
    m = glm::rotate(m, angles.x, glm::vec3(1, 0, 0));
    return glm::scale(m, static_scale(f));
}

}  // namespace

bool is_keyed(const Fields& f, const std::string& key) {
    const toml::node* n = f.raw().get(key);
    return n && n->is_table() && n->as_table()->contains("keys");
}

anim::Keys<glm::vec3> read_vec3_keys(Fields& f, const std::string& key, const TimeBase& tb,
                                     bool nonzero) {
    const std::string shape = nonzero ? "[x, y, z] (not zero)" : "[x, y, z]";
    const KeyTable kt = read_key_table(f, key, tb, shape);
    return convert_keys<glm::vec3>(f, kt, shape, [nonzero](const toml::node& n) {
        std::optional<glm::vec3> v = vec3_of(n);
        return v && nonzero && glm::length(*v) == 0 ? std::nullopt : v;
    });
}

anim::Keys<float> read_number_keys(Fields& f, const std::string& key, const TimeBase& tb, double lo,
                                   double hi) {
    char range[96];
    std::snprintf(range, sizeof range, "a number from %g to %g", lo, hi);
    const KeyTable kt = read_key_table(f, key, tb, range);
    return convert_keys<float>(f, kt, range, [lo, hi](const toml::node& n) -> std::optional<float> {
        const std::optional<double> v = number_of(n);
        if (!v || *v < lo || *v > hi) return std::nullopt;
        return float(*v);
    });
}

std::shared_ptr<const anim::TransformMotion> read_spin(Fields& f, const std::string& key) {
    Fields s = f.table(key);
    const glm::vec3 axis = s.vec3("axis", glm::vec3(0, 1, 0));
    if (glm::length(axis) == 0) s.fail("axis", "must not be zero");
    const float rate = float(s.number("rate", 1, -kBig, kBig));
    const glm::vec3 center = s.vec3("center", glm::vec3(0));
    const float phase = float(s.number("phase", 0, -kBig, kBig));
    s.finish();
    return anim::make_spin_motion(axis, rate, center, phase);
}

LocalTransform read_local_transform(Fields& f, const TimeBase& tb) {
    const bool keyed = is_keyed(f, "translate") || is_keyed(f, "rotate") || is_keyed(f, "scale");
    LocalTransform out;
    if (!keyed && !f.has("spin")) {
        out.fixed = static_transform(f);
        return out;
    }
    anim::Keys<glm::vec3> translate, scale;
    anim::RotationKeys rotate;
    if (is_keyed(f, "translate"))
        translate = read_vec3_keys(f, "translate", tb);
    else if (f.has("translate"))
        translate = constant(f.vec3("translate", glm::vec3(0)));
    if (is_keyed(f, "rotate")) {
        rotate = read_rotation_keys(f, "rotate", tb);
    } else if (f.has("rotate")) {
        const anim::Keys<glm::quat> q = constant(euler_quat(static_angles(f)));
        rotate.times = q.times;
        rotate.values = q.values;
    }
    if (is_keyed(f, "scale")) {
        const std::string shape = "a number or [x, y, z], not zero";
        scale = convert_keys<glm::vec3>(f, read_key_table(f, "scale", tb, shape), shape, scale_of);
    } else if (f.has("scale")) {
        scale = constant(static_scale(f));
    }
    out.motion = anim::make_trs_motion(std::move(translate), std::move(rotate), std::move(scale));
    if (f.has("spin")) out.motion = anim::make_product_motion(out.motion, read_spin(f, "spin"));
    return out;
}

}  // namespace dr
