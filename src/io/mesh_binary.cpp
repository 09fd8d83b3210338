#include "io/mesh_binary.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <vector>

#include "geom/mesh.h"
#include "io/file_checks.h"

namespace dr {

namespace {

std::string whole_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

// ---- PLY ----

struct Scalar {
    int size = 0;
    bool is_float = false, is_signed = false;
};

bool scalar_named(const std::string& name, Scalar& s) {
    static const std::pair<const char*, Scalar> kTypes[] = {
        {"char", {1, false, true}},    {"int8", {1, false, true}},    {"uchar", {1, false, false}},
        {"uint8", {1, false, false}},  {"short", {2, false, true}},   {"int16", {2, false, true}},
        {"ushort", {2, false, false}}, {"uint16", {2, false, false}}, {"int", {4, false, true}},
        {"int32", {4, false, true}},   {"uint", {4, false, false}},   {"uint32", {4, false, false}},
        {"float", {4, true, true}},    {"float32", {4, true, true}},  {"double", {8, true, true}},
        {"float64", {8, true, true}},
    };
    for (const auto& [n, t] : kTypes)
        if (name == n) return s = t, true;
    return false;
}

struct Property {
    std::string name;
    Scalar type;
    bool list = false;
    Scalar count;  // a list's length type
};

struct Element {
    std::string name;
    uint64_t count = 0;
    std::vector<Property> properties;
};

enum class PlyFormat { Ascii, LittleEndian, BigEndian };

struct PlyHeader {
    PlyFormat format = PlyFormat::Ascii;
    std::vector<Element> elements;
    size_t data_start = 0;  // byte offset after end_header's newline
    size_t lines = 0;       // header lines, for ASCII line numbers
    uint64_t vertices = 0;
};

[[noreturn]] void fail(const std::string& where, const std::string& what) {
    throw InputError(where + ": " + printable(what));
}

PlyHeader parse_ply_header(const std::string& path, const std::string& bytes) {
    PlyHeader h;
    size_t pos = 0;
    bool ended = false, has_format = false;
    while (!ended) {
        const size_t nl = bytes.find('\n', pos);
        if (nl == std::string::npos) fail(path, "the PLY header has no end_header line");
        const std::string line = bytes.substr(pos, nl - pos);
        pos = nl + 1;
        const std::string where = path + ":" + std::to_string(++h.lines);
        const std::vector<std::string> w = words_of(line);
        if (h.lines == 1) {
            if (w.size() != 1 || w[0] != "ply") fail(where, "not a PLY file (no 'ply' line)");
            continue;
        }
        if (w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
        if (w[0] == "format") {
            if (w.size() != 3)
                fail(where,
                     "expected 'format ascii|binary_little_endian|"
                     "binary_big_endian 1.0'");
            if (w[1] == "ascii")
                h.format = PlyFormat::Ascii;
            else if (w[1] == "binary_little_endian")
                h.format = PlyFormat::LittleEndian;
            else if (w[1] == "binary_big_endian")
                h.format = PlyFormat::BigEndian;
            else
                fail(where, "unknown PLY format '" + w[1] + "'");
            // OpenMesh reads the version as a number and loops forever when it is not one.
            if (w[2] != "1.0") fail(where, "PLY version '" + w[2] + "', expected 1.0");
            has_format = true;
        } else if (w[0] == "element") {
            Element e;
            if (w.size() != 3) fail(where, "expected 'element NAME COUNT'");
            e.name = w[1];
            auto [p, ec] = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
            if (ec != std::errc() || p != w[2].data() + w[2].size())
                fail(where, "element count '" + w[2] + "' is not a count");
            h.elements.push_back(e);
        } else if (w[0] == "property") {
            if (h.elements.empty()) fail(where, "a property before any element");
            Property p;
            const bool list = w.size() == 5 && w[1] == "list";
            if (!list && w.size() != 3)
                fail(where,
                     "expected 'property TYPE NAME' or 'property "
                     "list COUNT_TYPE TYPE NAME'");
            p.list = list;
            p.name = w.back();
            if (!scalar_named(w[w.size() - 2], p.type))
                fail(where, "unknown property type '" + w[w.size() - 2] + "'");
            if (list && (!scalar_named(w[2], p.count) || p.count.is_float))
                fail(where, "a list's length type must be an integer type, not '" + w[2] + "'");
            h.elements.back().properties.push_back(p);
        } else if (w[0] == "end_header") {
            ended = true;
        } else {
            fail(where, "unknown PLY header line '" + w[0] + "'");
        }
    }
    if (!has_format) fail(path, "the PLY header has no format line");
    h.data_start = pos;
    for (const Element& e : h.elements) {
        if (e.count > 0 && e.properties.empty())
            fail(path, "PLY element '" + e.name + "' has records but no properties");
        if (e.name == "vertex") h.vertices = e.count;
    }
    return h;
}

bool is_coordinate(const Element& e, const Property& p) {
    return e.name == "vertex" && (p.name == "x" || p.name == "y" || p.name == "z");
}
bool is_face_index_list(const Element& e, const Property& p) {
    return e.name == "face" && p.list && (p.name == "vertex_indices" || p.name == "vertex_index");
}

void check_coordinate(const std::string& where, const std::string& record, const Element& e,
                      const Property& p, double v) {
    if (is_coordinate(e, p) && !std::isfinite(v))
        fail(where, record + ": coordinate " + p.name + " is not a finite number");
}

void check_index(const std::string& where, double index, uint64_t vertices) {
    if (!(index >= 0 && index < double(vertices)))
        fail(where, "vertex index " + std::to_string(int64_t(index)) +
                        " is out of range (the file has " + std::to_string(vertices) +
                        " vertices)");
}

// ASCII data: tokens separated by blanks and newlines, read in declaration order.
class AsciiCursor {
  public:
    AsciiCursor(const std::string& path, const std::string& bytes, size_t pos, size_t line)
        : path_(path), bytes_(bytes), pos_(pos), line_(line + 1) {}

    std::string where() const { return path_ + ":" + std::to_string(line_); }

    // The next token as a number of `type`; strict: integers for integer types, finite floats.
    double number(const Scalar& type, const std::string& what) {
        skip_blanks();
        if (pos_ >= bytes_.size()) fail(where(), "the file ends early, in " + what);
        const size_t start = pos_;
        while (pos_ < bytes_.size() && !std::isspace(static_cast<unsigned char>(bytes_[pos_])))
            ++pos_;
        const char* b = bytes_.data() + start;
        const char* e = bytes_.data() + pos_;
        const std::string token(b, e);
        if (*b == '+' && e - b > 1) ++b;
        double v = 0;
        std::from_chars_result r;
        if (type.is_float) {
            r = std::from_chars(b, e, v);
        } else {
            int64_t i = 0;
            r = std::from_chars(b, e, i);
            v = double(i);
        }
        if (r.ec != std::errc() || r.ptr != e || !std::isfinite(v))
            fail(where(), "'" + token + "' is not a finite " +
                              (type.is_float ? "number" : "integer") + " (" + what + ")");
        return v;
    }

    bool at_end() {
        skip_blanks();
        return pos_ >= bytes_.size();
    }

  private:
    void skip_blanks() {
        while (pos_ < bytes_.size() && std::isspace(static_cast<unsigned char>(bytes_[pos_]))) {
            if (bytes_[pos_] == '\n') ++line_;
            ++pos_;
        }
    }
    const std::string& path_;
    const std::string& bytes_;
    size_t pos_;
    size_t line_;
};

// Binary data of either byte order, decoded on a little-endian host.
static_assert(std::endian::native == std::endian::little);
class BinaryCursor {
  public:
    BinaryCursor(const std::string& path, const std::string& bytes, size_t pos, bool big_endian)
        : path_(path), bytes_(bytes), pos_(pos), big_endian_(big_endian) {}

    std::string where() const { return path_ + ": byte " + std::to_string(pos_); }
    size_t remaining() const { return bytes_.size() - pos_; }

    double number(const Scalar& type, const std::string& what) {
        if (remaining() < size_t(type.size))
            fail(where(), "the file ends early, in " + what + " (truncated binary PLY)");
        unsigned char raw[8];
        std::memcpy(raw, bytes_.data() + pos_, size_t(type.size));
        pos_ += size_t(type.size);
        if (big_endian_) std::reverse(raw, raw + type.size);
        return decode(raw, type);
    }

  private:
    static double decode(const unsigned char* raw, const Scalar& t) {
        if (t.is_float) {
            if (t.size == 4) {
                float f;
                std::memcpy(&f, raw, 4);
                return f;
            }
            double d;
            std::memcpy(&d, raw, 8);
            return d;
        }
        uint64_t u = 0;
        std::memcpy(&u, raw, size_t(t.size));  // the low bytes, little-endian
        if (t.is_signed) {
            const int shift = 64 - 8 * t.size;
            return double(int64_t(u << shift) >> shift);
        }
        return double(u);
    }
    const std::string& path_;
    const std::string& bytes_;
    size_t pos_;
    bool big_endian_;
};

// The least bytes (binary) or characters (ASCII, a digit and a blank) a record can take: a
// header's counts are checked against the file size before anything is walked or allocated.
uint64_t least_record_size(const Element& e, bool ascii) {
    uint64_t n = 0;
    for (const Property& p : e.properties)
        n += ascii ? 2 : uint64_t(p.list ? p.count.size : p.type.size);
    return n;
}

template <class Cursor>
void walk_records(const PlyHeader& h, Cursor& cursor) {
    for (const Element& e : h.elements) {
        for (uint64_t r = 0; r < e.count; ++r) {
            const std::string record = e.name + " " + std::to_string(r);
            for (const Property& p : e.properties) {
                if (!p.list) {
                    const double v = cursor.number(p.type, record + " " + p.name);
                    check_coordinate(cursor.where(), record, e, p, v);
                    continue;
                }
                const double n = cursor.number(p.count, record + " " + p.name + " length");
                if (n < 0) fail(cursor.where(), record + ": a negative list length");
                for (uint64_t k = 0; k < uint64_t(n); ++k) {
                    const double v = cursor.number(p.type, record + " " + p.name);
                    if (is_face_index_list(e, p)) check_index(cursor.where(), v, h.vertices);
                }
            }
        }
    }
}

// ---- STL ----

bool starts_with_solid(const std::string& bytes) {
    size_t i = 0;
    while (i < bytes.size() && std::isspace(static_cast<unsigned char>(bytes[i]))) ++i;
    return bytes.compare(i, 5, "solid") == 0;
}

void check_ascii_stl(const std::string& path, const std::string& bytes) {
    std::istringstream in(bytes);
    std::string line;
    size_t vertices = 0;
    for (size_t n = 1; std::getline(in, line); ++n) {
        const std::vector<std::string> w = words_of(line);
        if (w.empty() || w[0] != "vertex") continue;
        const std::string where = path + ":" + std::to_string(n);
        if (w.size() != 4) fail(where, "a vertex needs three coordinates");
        for (size_t k = 1; k < 4; ++k) {
            float v;
            const char* b = w[k].data() + (w[k][0] == '+' && w[k].size() > 1 ? 1 : 0);
            const char* e = w[k].data() + w[k].size();
            auto [p, ec] = std::from_chars(b, e, v);
            if (ec != std::errc() || p != e || !std::isfinite(v))
                fail(where, "'" + w[k] + "' is not a finite number");
        }
        ++vertices;
    }
    if (vertices % 3 != 0)
        fail(path, "the ASCII STL has " + std::to_string(vertices) +
                       " vertices, not three per facet (truncated?)");
}

}  // namespace

void check_ply_file(const std::string& path) {
    const std::string bytes = whole_file(path);
    const PlyHeader h = parse_ply_header(path, bytes);
    const bool ascii = h.format == PlyFormat::Ascii;
    uint64_t room = bytes.size() - h.data_start;
    for (const Element& e : h.elements) {
        const uint64_t least = least_record_size(e, ascii);
        if (least > 0 && e.count > room / least)
            fail(path, "the header promises " + std::to_string(e.count) + " " + e.name +
                           " records, more than the file's " +
                           std::to_string(bytes.size() - h.data_start) + " data bytes can hold");
        room -= e.count * least;
    }
    if (ascii) {
        AsciiCursor cursor(path, bytes, h.data_start, h.lines);
        walk_records(h, cursor);
        if (!cursor.at_end())
            fail(cursor.where(), "more data than the header declares (wrong element counts?)");
    } else {
        BinaryCursor cursor(path, bytes, h.data_start, h.format == PlyFormat::BigEndian);
        walk_records(h, cursor);
    }
}

void check_stl_file(const std::string& path) {
    const std::string bytes = whole_file(path);
    if (bytes.size() >= 84) {
        uint32_t count;
        std::memcpy(&count, bytes.data() + 80, 4);  // STL is little-endian, as is every host here
        if (bytes.size() == 84 + 50 * uint64_t(count)) return;  // binary; check_mesh sees NaNs
        if (!starts_with_solid(bytes))
            fail(path, "a binary STL whose header promises " + std::to_string(count) +
                           " triangles (" + std::to_string(84 + 50 * uint64_t(count)) +
                           " bytes) but the file has " + std::to_string(bytes.size()) +
                           " bytes (truncated?)");
    } else if (!starts_with_solid(bytes)) {
        fail(path, "neither a binary STL (shorter than its 84-byte header) nor ASCII ('solid')");
    }
    check_ascii_stl(path, bytes);
}

}  // namespace dr
