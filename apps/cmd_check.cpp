// scanforge check MESH: the project's own printability validator. Exit 0 only when printable.
#include <memory>
#include <cstdio>

#include "apps/cli_limits.hpp"
#include "apps/commands.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string mesh;
  bool json = false;
  LimitCliOptions limits;
};

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand("check", "Check that a mesh (STL, OBJ, PLY, OFF) is closed, manifold and printable");
  sub->add_option("MESH", a->mesh, "Mesh file")->required();
  sub->add_flag("--json", a->json, "Print the report as JSON");
  a->limits.add_to(sub, false, true);
  add_command(sub, [a]() -> int {
    Limits limits = default_limits();
    a->limits.apply(limits);
    Mesh m = read_mesh(a->mesh, limits);
    MeshCheckReport r = check_mesh(m);
    if (a->json) {
      std::printf("%s\n", to_json(r).c_str());
    } else {
      std::printf("mesh               %s\n", a->mesh.c_str());
      std::printf("vertices           %zu\ntriangles          %zu\ncomponents         %zu\n", r.vertices, r.triangles,
                  r.components);
      std::printf("boundary edges     %zu\nnon-manifold edges %zu\nnon-manifold verts %zu\n", r.boundary_edges,
                  r.nonmanifold_edges, r.nonmanifold_vertices);
      std::printf("degenerate tris    %zu\ncoincident verts   %zu\nmisoriented edges  %zu\n", r.degenerate_triangles,
                  r.coincident_vertices, r.misoriented_edges);
      std::printf("euler              %lld\nvolume             %.6g\narea               %.6g\n", r.euler, r.volume,
                  r.area);
      for (std::size_t i = 0; i < r.component_reports.size() && i < 20; ++i) {
        const auto& c = r.component_reports[i];
        std::printf("  component %zu: %zu triangles, euler %lld, genus %lld, volume %.6g%s\n", i, c.triangles,
                    c.euler, c.genus, c.volume, c.boundary_edges ? " (open)" : "");
      }
      if (r.component_reports.size() > 20) std::printf("  ... %zu more components\n", r.component_reports.size() - 20);
      for (const auto& p : r.problems) std::printf("problem            %s\n", p.c_str());
      std::printf("verdict            %s\n", r.printable ? "PRINTABLE" : "NOT PRINTABLE");
    }
    return r.printable ? 0 : 1;
  });
}

const CommandRegistrar reg(30, register_fn);
}  // namespace
}  // namespace scanforge::cli
