#include "io/json.h"

#include <cctype>
#include <cstdlib>
#include <cstring>

namespace dr {

const Json* Json::get(const std::string& key) const {
    if (type != Type::object) return nullptr;
    for (size_t i = 0; i < keys.size(); ++i)
        if (keys[i] == key) return &values[i];
    return nullptr;
}

const Json& Json::at(const std::string& key) const {
    const Json* v = get(key);
    if (!v) throw JsonError("no member '" + key + "'");
    return *v;
}

namespace {

constexpr int kMaxDepth = 64;

class JsonReader {
  public:
    explicit JsonReader(std::string_view text) : s_(text) {}

    Json document() {
        Json v = value(0);
        space();
        if (i_ != s_.size()) fail("text after the value");
        return v;
    }

  private:
    [[noreturn]] void fail(const std::string& what) const {
        throw JsonError("at byte " + std::to_string(i_) + ": " + what);
    }

    void space() {
        while (i_ < s_.size() &&
               (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r'))
            ++i_;
    }

    bool take(char c) {
        space();
        if (i_ < s_.size() && s_[i_] == c) {
            ++i_;
            return true;
        }
        return false;
    }

    void expect(char c) {
        if (!take(c)) fail(std::string("expected '") + c + "'");
    }

    bool word(const char* w) {
        const size_t n = std::strlen(w);
        if (s_.compare(i_, n, w) != 0) return false;
        i_ += n;
        return true;
    }

    Json value(int depth) {
        if (depth > kMaxDepth) fail("nested too deeply");
        space();
        if (i_ >= s_.size()) fail("expected a value");
        Json v;
        const char c = s_[i_];
        if (c == '{') return object(depth);
        if (c == '[') return array(depth);
        if (c == '"') {
            v.type = Json::Type::string;
            v.text = string();
        } else if (word("true")) {
            v.type = Json::Type::boolean;
            v.boolean = true;
        } else if (word("false")) {
            v.type = Json::Type::boolean;
        } else if (!word("null")) {
            v.type = Json::Type::number;
            v.number = number();
        }
        return v;
    }

    Json object(int depth) {
        Json v;
        v.type = Json::Type::object;
        expect('{');
        if (take('}')) return v;
        do {
            space();
            if (i_ >= s_.size() || s_[i_] != '"') fail("expected a member name");
            v.keys.push_back(string());
            expect(':');
            v.values.push_back(value(depth + 1));
        } while (take(','));
        expect('}');
        return v;
    }

    Json array(int depth) {
        Json v;
        v.type = Json::Type::array;
        expect('[');
        if (take(']')) return v;
        do v.items.push_back(value(depth + 1));
        while (take(','));
        expect(']');
        return v;
    }

    size_t digits() {
        const size_t from = i_;
        while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
        return i_ - from;
    }

    // -?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?, and nothing looser.
    double number() {
        const size_t start = i_;
        if (i_ < s_.size() && s_[i_] == '-') ++i_;
        if (i_ < s_.size() && s_[i_] == '0')
            ++i_;
        else if (digits() == 0)
            fail("expected a value");
        if (i_ < s_.size() && s_[i_] == '.') {
            ++i_;
            if (digits() == 0) fail("bad fraction");
        }
        if (i_ < s_.size() && (s_[i_] == 'e' || s_[i_] == 'E')) {
            ++i_;
            if (i_ < s_.size() && (s_[i_] == '+' || s_[i_] == '-')) ++i_;
            if (digits() == 0) fail("bad exponent");
        }
        return std::strtod(std::string(s_.substr(start, i_ - start)).c_str(), nullptr);
    }

    std::string string() {
        ++i_;  // the opening quote
        std::string out;
        for (;;) {
            if (i_ >= s_.size()) fail("unterminated string");
            const char c = s_[i_++];
            if (c == '"') return out;
            if (static_cast<unsigned char>(c) < 0x20) fail("control character in a string");
            if (c == '\\')
                escape(out);
            else
                out += c;
        }
    }

    void escape(std::string& out) {
        if (i_ >= s_.size()) fail("unterminated escape");
        const char e = s_[i_++];
        const char* from = "\"\\/bfnrt";
        const char* to = "\"\\/\b\f\n\r\t";
        if (const char* at = std::strchr(from, e); at && e != '\0')
            out += to[at - from];
        else if (e == 'u')
            out += code_point();
        else
            fail(std::string("bad escape \\") + e);
    }

    // The UTF-8 of one \uXXXX unit (a surrogate half is encoded as it stands: names only need to
    // compare equal to themselves).
    std::string code_point() {
        for (size_t k = 0; k < 4; ++k)
            if (i_ + k >= s_.size() || !std::isxdigit(static_cast<unsigned char>(s_[i_ + k])))
                fail("bad \\u escape");
        const unsigned long u = std::strtoul(std::string(s_.substr(i_, 4)).c_str(), nullptr, 16);
        i_ += 4;
        std::string out;
        if (u < 0x80) {
            out += char(u);
        } else if (u < 0x800) {
            out += char(0xC0 | (u >> 6));
            out += char(0x80 | (u & 0x3F));
        } else {
            out += char(0xE0 | (u >> 12));
            out += char(0x80 | ((u >> 6) & 0x3F));
            out += char(0x80 | (u & 0x3F));
        }
        return out;
    }

    std::string_view s_;
    size_t i_ = 0;
};

}  // namespace

Json parse_json(std::string_view text) {
    return JsonReader(text).document();
}

}  // namespace dr
