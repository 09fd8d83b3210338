#pragma once
// Reading TOML tables with the checks every sequence-file key gets: a table being read remembers
// which keys were read, so that leftovers are reported as unknown keys, and turns every type or
// range problem into an InputError with file:line:column and the key's full dotted name.
#include <toml++/toml.h>

#include <cmath>
#include <cstdio>
#include <glm/glm.hpp>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "geom/mesh.h"

namespace dr {

inline constexpr double kBig = 1e30;

inline std::string location(const std::string& file, const toml::source_region& src) {
    return file + ":" + std::to_string(src.begin.line) + ":" + std::to_string(src.begin.column);
}

class Fields {
  public:
    Fields(const toml::table& t, std::string file, std::string prefix)
        : t_(t), file_(std::move(file)), prefix_(std::move(prefix)) {}

    bool has(const std::string& key) const { return t_.contains(key); }
    std::string name(const std::string& key) const {
        return prefix_.empty() ? key : prefix_ + "." + key;
    }
    [[noreturn]] void fail(const std::string& key, const std::string& what) const {
        const toml::node* n = t_.get(key);
        throw InputError(location(file_, n ? n->source() : t_.source()) + ": " + name(key) + ": " +
                         what);
    }
    [[noreturn]] void fail_table(const std::string& what) const {
        throw InputError(location(file_, t_.source()) + ": " +
                         (prefix_.empty() ? "" : prefix_ + ": ") + what);
    }
    const toml::node* node(const std::string& key) {
        used_.insert(key);
        return t_.get(key);
    }

    double number(const std::string& key, double fallback, double lo, double hi) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        std::optional<double> v = n->value<double>();
        if (!v || !(n->is_integer() || n->is_floating_point())) fail(key, "expected a number");
        if (!std::isfinite(*v) || *v < lo || *v > hi)
            fail(key, "expected a number from " + fmt(lo) + " to " + fmt(hi) + ", got " + fmt(*v));
        return *v;
    }
    int integer(const std::string& key, int fallback, int lo, int hi) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_integer()) fail(key, "expected a whole number");
        const int64_t v = *n->value<int64_t>();
        if (v < lo || v > hi)
            fail(key, "expected a whole number from " + std::to_string(lo) + " to " +
                          std::to_string(hi) + ", got " + std::to_string(v));
        return int(v);
    }
    std::string string(const std::string& key, const std::string& fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_string()) fail(key, "expected a string");
        return *n->value<std::string>();
    }
    std::string required_string(const std::string& key) {
        if (!has(key)) fail_table(name(key) + " is required");
        return string(key, "");
    }
    bool boolean(const std::string& key, bool fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_boolean()) fail(key, "expected true or false");
        return *n->value<bool>();
    }
    glm::vec3 vec3(const std::string& key, glm::vec3 fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        const toml::array* a = n->as_array();
        if (!a || a->size() != 3) fail(key, "expected an array of 3 numbers");
        glm::vec3 v;
        for (int i = 0; i < 3; ++i) {
            std::optional<double> x = (*a)[size_t(i)].value<double>();
            if (!x || !std::isfinite(*x)) fail(key, "expected an array of 3 finite numbers");
            v[i] = float(*x);
        }
        return v;
    }
    // A colour: [r, g, b] or one number for grey; non-negative.
    glm::vec3 color(const std::string& key, glm::vec3 fallback) {
        const toml::node* n = t_.get(key);
        glm::vec3 c =
            n && !n->is_array() ? glm::vec3(float(number(key, 0, 0, 1e6))) : vec3(key, fallback);
        if (c.x < 0 || c.y < 0 || c.z < 0) fail(key, "colour components must not be negative");
        return c;
    }
    Fields table(const std::string& key) {
        const toml::node* n = node(key);
        static const toml::table empty;
        if (!n) return Fields(empty, file_, name(key));
        if (!n->is_table()) fail(key, "expected a table");
        return Fields(*n->as_table(), file_, name(key));
    }
    // Each element of an array of tables, as Fields named key[i].
    std::vector<Fields> tables(const std::string& key) {
        std::vector<Fields> out;
        const toml::node* n = node(key);
        if (!n) return out;
        const toml::array* a = n->as_array();
        if (!a) fail(key, "expected an array of tables ([[" + key + "]] or [{...}, ...])");
        for (size_t i = 0; i < a->size(); ++i) {
            const toml::table* t = (*a)[i].as_table();
            if (!t)
                throw InputError(location(file_, (*a)[i].source()) + ": " + name(key) + "[" +
                                 std::to_string(i) + "]: expected a table");
            out.emplace_back(*t, file_, name(key) + "[" + std::to_string(i) + "]");
        }
        return out;
    }
    // Reports the first key that nothing read.
    void finish() const {
        for (const auto& [k, v] : t_)
            if (!used_.count(std::string(k.str())))
                throw InputError(location(file_, v.source()) + ": " + name(std::string(k.str())) +
                                 ": unknown key");
    }
    const std::string& file() const { return file_; }
    const toml::table& raw() const { return t_; }

  private:
    static std::string fmt(double v) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%g", v);
        return buf;
    }
    const toml::table& t_;
    std::string file_, prefix_;
    std::set<std::string> used_;
};

}  // namespace dr
