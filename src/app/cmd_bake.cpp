// `deformray bake`: writes one mesh of a sequence, deformed, as one OBJ file per frame: the
// exchange format of simulated cloth and fluids, and what mesh sequences and morphs play back.
#include <cstdio>
#include <filesystem>

#include "app/commands.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/sequence.h"

namespace dr::app {

namespace {

struct BakeArgs {
    std::string sequence, mesh, pattern, frames;
    bool overwrite = false;
};

void write_obj(const TriangleMesh& m, const std::string& path) {
    const std::filesystem::path target(path), temp = target.string() + ".partial";
    std::FILE* f = std::fopen(temp.c_str(), "w");
    if (!f) throw InputError(path + ": cannot be opened for writing");
    std::fprintf(f, "# deformray bake: %zu vertices, %zu triangles\n", m.vertex_count(),
                 m.triangle_count());
    for (const glm::vec3& p : m.current) std::fprintf(f, "v %.9g %.9g %.9g\n", p.x, p.y, p.z);
    for (const glm::uvec3& t : m.indices)
        std::fprintf(f, "f %u %u %u\n", t.x + 1, t.y + 1, t.z + 1);
    const bool ok = std::ferror(f) == 0;
    if (std::fclose(f) != 0 || !ok) throw InputError(path + ": write failed");
    std::error_code ec;
    std::filesystem::rename(temp, target, ec);
    if (ec) {
        std::filesystem::remove(temp, ec);
        throw OutputError(path + ": cannot be written: " + ec.message());
    }
}

int run_bake(const BakeArgs& a) {
    Sequence seq = load_sequence(a.sequence);
    const SequenceSettings& s = seq.settings;
    MeshObject* obj = nullptr;
    for (MeshObject& m : seq.scene.meshes)
        if (m.name == a.mesh) obj = &m;
    if (!obj)
        throw InputError("--mesh " + a.mesh + ": " + a.sequence + " has no mesh of that name");
    const FramePattern pattern(a.pattern);
    if (!pattern.has_frame_field() && s.frame_count > 1)
        throw InputError("-o " + a.pattern + ": needs a frame field (#### or %04d)");
    const std::filesystem::path dir =
        std::filesystem::path(pattern.path(s.first_frame)).parent_path();
    if (!dir.empty()) create_output_dir(dir);
    for (int frame = s.first_frame; frame <= s.last_frame(); ++frame) {
        const std::string path = pattern.path(frame);
        if (!a.overwrite && path_exists(path))
            throw InputError(path + ": exists; pass --overwrite to replace it");
        anim::deform(obj->mesh.rest, obj->rest_info, obj->deformers, s.time_of(frame),
                     obj->mesh.current);
        write_obj(obj->mesh, path);
    }
    return 0;
}

}  // namespace

Action add_bake(CLI::App& app) {
    auto a = std::make_shared<BakeArgs>();
    CLI::App* cmd =
        app.add_subcommand("bake", "write a sequence's deformed mesh as one OBJ per frame");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("--mesh", a->mesh, "name of the mesh to bake")->required();
    cmd->add_option("-o,--output", a->pattern, "output pattern, e.g. baked/cloth.####.obj")
        ->required();
    cmd->add_flag("--overwrite", a->overwrite, "replace existing files");
    return [a] { return run_bake(*a); };
}

}  // namespace dr::app
