#include "io/deform_spec.h"

#include <filesystem>

#include "anim/keyframes.h"
#include "anim/procedural.h"
#include "anim/skinning.h"
#include "io/mesh_io.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

int axis(Fields& f, const std::string& key, const std::string& fallback) {
    const int a = anim::axis_index(f.string(key, fallback));
    if (a < 0) f.fail(key, "expected \"x\", \"y\" or \"z\"");
    return a;
}

float num(Fields& f, const std::string& key, float fallback, double lo = -kBig, double hi = kBig) {
    return float(f.number(key, fallback, lo, hi));
}

anim::Playback read_playback(Fields& f) {
    anim::Playback p;
    p.start = num(f, "start", p.start, 0);
    p.end = num(f, "end", p.end);
    p.rate = num(f, "rate", p.rate);
    p.loop = f.boolean("loop", p.loop);
    if (p.end >= 0 && p.end <= p.start)
        f.fail("end", "must be greater than start (or negative for the clip's end)");
    return p;
}

std::unique_ptr<anim::Deformer> read_wave(Fields& f) {
    anim::WaveParams p;
    p.amplitude = num(f, "amplitude", p.amplitude);
    p.wavelength = num(f, "wavelength", p.wavelength, 1e-9);
    p.speed = num(f, "speed", p.speed);
    p.along = axis(f, "along", "x");
    p.displace = axis(f, "displace", "y");
    return anim::make_wave(p);
}

std::unique_ptr<anim::Deformer> read_twist(Fields& f) {
    anim::TwistParams p;
    p.rate = num(f, "rate", p.rate);
    p.frequency = num(f, "frequency", p.frequency, 0);
    p.axis = axis(f, "axis", "y");
    return anim::make_twist(p);
}

std::unique_ptr<anim::Deformer> read_bend(Fields& f) {
    anim::BendParams p;
    p.angle = num(f, "angle", p.angle);
    p.frequency = num(f, "frequency", p.frequency, 0);
    p.along = axis(f, "along", "y");
    p.toward = axis(f, "toward", "x");
    if (p.along == p.toward) f.fail("toward", "must differ from along");
    return anim::make_bend(p);
}

std::unique_ptr<anim::Deformer> read_taper(Fields& f) {
    anim::TaperParams p;
    p.amount = num(f, "amount", p.amount, -1.9, 1.9);
    p.frequency = num(f, "frequency", p.frequency, 0);
    p.axis = axis(f, "axis", "y");
    return anim::make_taper(p);
}

std::unique_ptr<anim::Deformer> read_pulse(Fields& f) {
    anim::PulseParams p;
    p.amount = num(f, "amount", p.amount, -0.99, 10);
    p.frequency = num(f, "frequency", p.frequency, 0);
    return anim::make_pulse(p);
}

std::unique_ptr<anim::Deformer> read_noise(Fields& f) {
    anim::NoiseParams p;
    p.amplitude = num(f, "amplitude", p.amplitude);
    p.frequency = num(f, "frequency", p.frequency, 0);
    p.speed = num(f, "speed", p.speed);
    return anim::make_noise(p);
}

std::unique_ptr<anim::Deformer> read_explode(Fields& f, const TriangleMesh& mesh) {
    anim::ExplodeParams p;
    p.speed = num(f, "speed", p.speed);
    p.spin = num(f, "spin", p.spin);
    p.start = num(f, "start", p.start, 0);
    p.gravity = num(f, "gravity", p.gravity);
    p.seed = uint32_t(f.integer("seed", int(p.seed), 0, 1 << 30));
    return anim::make_explode(p, mesh);
}

std::unique_ptr<anim::Deformer> read_chain(Fields& f, const TriangleMesh& mesh) {
    anim::ChainRigParams p;
    p.bones = f.integer("bones", p.bones, 1, 256);
    p.amplitude = num(f, "amplitude", p.amplitude);
    p.frequency = num(f, "frequency", p.frequency, 1e-6);
    p.bend_axis = f.has("bend_axis") ? axis(f, "bend_axis", "x") : -1;
    auto skin = std::make_shared<anim::Skin>(anim::make_chain_rig(mesh, p));
    return anim::make_skinning(std::move(skin), 0, anim::Playback{}, mesh.rest);
}

// Morph: the rest shape, then each target, one every `period` seconds, looping back to the rest.
std::unique_ptr<anim::Deformer> read_morph(Fields& f, const DeformTarget& target) {
    const toml::node* n = f.node("targets");
    const toml::array* list = n ? n->as_array() : nullptr;
    if (!list || list->empty()) f.fail("targets", "expected a non-empty array of mesh file names");
    const float period = num(f, "period", 1, 1e-6);
    auto track = std::make_shared<anim::KeyframeTrack>();
    track->times.push_back(0);
    track->shapes.push_back(target.mesh->rest);
    for (size_t i = 0; i < list->size(); ++i) {
        std::optional<std::string> name = (*list)[i].value<std::string>();
        if (!name) f.fail("targets", "expected file names (strings)");
        fs::path p(*name);
        if (p.is_relative()) p = fs::path(target.sequence_path).parent_path() / p;
        TriangleMesh shape;
        try {
            shape = load_mesh(p.string());
        } catch (const InputError& e) {
            f.fail("targets", e.what());
        }
        if (shape.vertex_count() != target.mesh->vertex_count())
            f.fail("targets", p.string() + ": has " + std::to_string(shape.vertex_count()) +
                                  " vertices, the mesh has " +
                                  std::to_string(target.mesh->vertex_count()));
        for (auto& q : shape.rest) q = glm::vec3(target.fit * glm::vec4(q, 1.f));
        track->times.push_back(period * float(i + 1));
        track->shapes.push_back(std::move(shape.rest));
    }
    track->times.push_back(period * float(list->size() + 1));
    track->shapes.push_back(target.mesh->rest);
    anim::Playback playback;
    playback.loop = f.boolean("loop", true);
    return anim::make_keyframes(std::move(track), playback);
}

int clip_index(Fields& f, const ImportedAnimation& imp) {
    const toml::node* n = f.node("clip");
    if (!n) return 0;
    if (n->is_integer()) {
        const int64_t i = *n->value<int64_t>();
        if (i < 0 || size_t(i) >= std::max<size_t>(imp.clip_names.size(), 1))
            f.fail("clip", "no clip number " + std::to_string(i) + " (the file has " +
                               std::to_string(imp.clip_names.size()) + ")");
        return int(i);
    }
    std::optional<std::string> name = n->value<std::string>();
    if (!name) f.fail("clip", "expected a clip name or number");
    for (size_t i = 0; i < imp.clip_names.size(); ++i)
        if (imp.clip_names[i] == *name) return int(i);
    std::string known;
    for (const auto& c : imp.clip_names) known += (known.empty() ? "" : ", ") + c;
    f.fail("clip", "no clip named '" + *name +
                       "' (the file has: " + (known.empty() ? "none" : known) + ")");
}

std::unique_ptr<anim::Deformer> read_clip(Fields& f, const DeformTarget& target) {
    const ImportedAnimation* imp = target.imported;
    if (!imp || !has_clip_animation(*imp))
        f.fail("type", "'clip' plays a mesh file's own animation, and this mesh's file has none");
    const anim::Playback playback = read_playback(f);
    if (imp->clip_names.empty() && !imp->keyframes)
        f.fail("type", "the file has a skeleton or shape keys but no animation clips");
    const int clip = imp->keyframes ? 0 : clip_index(f, *imp);
    return anim::then_transform(make_clip_deformer(*imp, clip, playback), target.fit);
}

bool is_explode(const Fields& f) {
    const toml::node* n = f.raw().get("type");
    return n && n->value<std::string>() == std::string("explode");
}

}  // namespace

anim::DeformerList read_deformers(Fields& mesh_fields, DeformTarget& target) {
    std::vector<Fields> specs = mesh_fields.tables("deform");
    anim::DeformerList out;
    bool exploding = false;
    for (const Fields& f : specs) exploding |= is_explode(f);
    // Triangles can only fly apart if they share no vertices.
    if (exploding) *target.mesh = anim::unweld(*target.mesh);
    for (Fields& f : specs) {
        const std::string type = f.required_string("type");
        std::unique_ptr<anim::Deformer> d;
        const bool per_vertex =
            type == "clip" || type == "morph" || type == "chain" || type == "explode";
        if (target.mesh_sequence && per_vertex)
            f.fail("type",
                   "'" + type + "' keeps per-vertex data, so it cannot deform a mesh sequence");
        if (exploding && (type == "clip" || type == "morph" || type == "chain"))
            f.fail("type",
                   "'" + type + "' cannot be combined with explode (explode unwelds the mesh)");
        if (type == "wave")
            d = read_wave(f);
        else if (type == "twist")
            d = read_twist(f);
        else if (type == "bend")
            d = read_bend(f);
        else if (type == "taper")
            d = read_taper(f);
        else if (type == "pulse")
            d = read_pulse(f);
        else if (type == "noise")
            d = read_noise(f);
        else if (type == "explode")
            d = read_explode(f, *target.mesh);
        else if (type == "chain")
            d = read_chain(f, *target.mesh);
        else if (type == "morph")
            d = read_morph(f, target);
        else if (type == "clip")
            d = read_clip(f, target);
        else
            f.fail("type",
                   "unknown deformer '" + type +
                       "' (expected wave, twist, bend, taper, pulse, noise, explode, chain, "
                       "morph or clip)");
        f.finish();
        out.push_back(std::move(d));
    }
    return out;
}

}  // namespace dr
