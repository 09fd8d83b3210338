#pragma once
// A strict JSON reader (RFC 8259), with a depth limit for hostile files: what reads glTF files'
// animation samplers, and what the tests read the sweep's JSON report with.
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace dr {

struct Json {
    enum class Type { null, boolean, number, string, array, object };
    Type type = Type::null;
    bool boolean = false;
    double number = 0;
    std::string text;
    std::vector<Json> items;  // array
    // An object, in file order, as two lists: a pair holding the incomplete Json does not compile
    // under clang's libstdc++ checks (the sanitizer builds).
    std::vector<std::string> keys;
    std::vector<Json> values;

    // The member's value (the first, where a key repeats), or null when there is none or this is
    // not an object.
    const Json* get(const std::string& key) const;
    // The same, throwing JsonError when there is none.
    const Json& at(const std::string& key) const;
};

// What is wrong with a text, and at which byte.
struct JsonError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// The one value the text holds, surrounded by nothing but white space.
Json parse_json(std::string_view text);

}  // namespace dr
