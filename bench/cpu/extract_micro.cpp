// Extraction micro-benchmark (issue 6): loads a saved volume once, then runs the CPU
// extractor N times in one process and prints the min / median wall time and a fingerprint
// (FNV-1a 64) of the mesh arrays, so that a change to src/extract can be timed without
// process start-up and .npy decoding, and checked to give the same bytes.
//
//   extract_micro V.npy [--repeats N] [--threads N] [--no-normals] [--keep-all] [--stages] [--finish]
//                 [--cpu-time] [--dump FILE]
//
// --dump writes the raw arrays (positions, normals, triangles) for a byte-exact comparison.
// With --stages it also times the three stages separately (plan: checks, policy-filled field,
// active blocks; cells: count / scan / emit; finish: cleanup and statistics). With --finish
// it times the steps after extraction that `scanforge mesh V.npy -o out.stl` runs before the
// file is written: the printer transform, the final check_mesh and the STL encoding (bytes in
// memory). --cpu-time times the calling thread's CPU time instead of wall time (use it with
// --threads 1 to compare the work of two versions on a busy machine).
// A CMake target of bench/ (build/extract_micro); bench/cpu/run.sh builds and runs it.
#include <oneapi/tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <string>
#include <vector>

#include "extract/extract_cpu.hpp"
#include "scanforge/error.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"
#include "scanforge/volume.hpp"

namespace {
/// Wall time, or with --cpu-time the calling thread's CPU time (with --threads 1 every task
/// runs on the calling thread, so it is the work done, little disturbed by other processes on
/// a shared machine).
bool g_cpu_time = false;
struct Clock {
  using time_point = double;
  static double now() {
    if (g_cpu_time) {
      timespec ts;
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
      return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
    }
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  }
};

/// Per-step times of repeated runs of three consecutive steps; prints medians in ms.
struct ThreeSteps {
  std::vector<double> t[3];
  void add(double t0, double t1, double t2, double t3) {
    t[0].push_back(t1 - t0);
    t[1].push_back(t2 - t1);
    t[2].push_back(t3 - t2);
  }
  double median_ms(int k) const {
    std::vector<double> v = t[k];
    std::sort(v.begin(), v.end());
    return 1e3 * v[v.size() / 2];
  }
};

std::uint64_t fnv(const void* data, std::size_t n, std::uint64_t h) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: extract_micro V.npy [--repeats N] [--threads N] [--no-normals] [--keep-all] [--stages] [--finish] [--cpu-time] [--dump FILE]\n");
    return 2;
  }
  std::string vol_path = argv[1], dump;
  int repeats = 10, threads = 0;
  bool stages = false, finish = false;
  scanforge::ExtractParams params;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--repeats" && i + 1 < argc) repeats = std::atoi(argv[++i]);
    else if (a == "--threads" && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (a == "--no-normals") params.compute_normals = false;
    else if (a == "--keep-all") params.keep_all = true;
    else if (a == "--dump" && i + 1 < argc) dump = argv[++i];
    else if (a == "--stages") stages = true;
    else if (a == "--finish") finish = true;
    else if (a == "--cpu-time") g_cpu_time = true;
    else {
      std::fprintf(stderr, "extract_micro: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  if (repeats < 1) repeats = 1;
  std::unique_ptr<tbb::global_control> gc;
  if (threads > 0) gc = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, threads);
  try {
    const scanforge::TsdfVolume vol = scanforge::load_volume(vol_path);
    std::vector<double> t;
    scanforge::ExtractResult r;
    for (int i = 0; i < repeats; ++i) {
      const double t0 = Clock::now();
      r = scanforge::extract_surface(vol, params, scanforge::Device::cpu);
      t.push_back(Clock::now() - t0);
    }
    std::vector<double> s = t;
    std::sort(s.begin(), s.end());
    std::uint64_t h = 1469598103934665603ull;
    const auto& m = r.mesh;
    h = fnv(m.positions.data(), m.positions.size() * sizeof(m.positions[0]), h);
    h = fnv(m.normals.data(), m.normals.size() * sizeof(m.normals[0]), h);
    h = fnv(m.triangles.data(), m.triangles.size() * sizeof(m.triangles[0]), h);
    std::printf("extract_micro %s: %zu vertices %zu triangles; first %.2f ms; min %.2f ms median %.2f ms (%d runs); "
                "fnv %016llx; area %.9g unobserved %.9g box %.9g ambiguous %zu kept %zu dropped %zu\n",
                vol_path.c_str(), m.positions.size(), m.triangles.size(), 1e3 * t.front(), 1e3 * s.front(), 1e3 * s[s.size() / 2],
                repeats, (unsigned long long)h, r.stats.area_m2, r.stats.area_closed_unobserved_m2,
                r.stats.area_closed_box_m2, r.stats.ambiguous_faces, r.stats.components_kept,
                r.stats.components_dropped);
    if (stages) {
      ThreeSteps st;
      std::size_t active = 0, cells = 0;
      for (int i = 0; i < repeats; ++i) {
        const auto t0 = Clock::now();
        const auto plan = scanforge::extract_detail::plan_extraction(vol, params);
        const auto t1 = Clock::now();
        auto raw = scanforge::extract_cells_cpu(plan, params);
        const auto t2 = Clock::now();
        const auto res = scanforge::extract_detail::finish_extraction(plan, std::move(raw), params);
        st.add(t0, t1, t2, Clock::now());
        active = plan.active_count();
        cells = plan.cells_visited;
      }
      std::printf("extract_micro stages (median ms): plan %.2f cells %.2f finish %.2f; %zu active cell blocks, %zu cells\n",
                  st.median_ms(0), st.median_ms(1), st.median_ms(2), active, cells);
    }
    if (finish) {
      ThreeSteps st;
      std::size_t bytes = 0;
      bool printable = true;
      for (int i = 0; i < repeats; ++i) {
        const auto t0 = Clock::now();
        const scanforge::Mesh out = scanforge::transformed(m, scanforge::printer_transform(m, {0, 1, 0}), 1000.0);
        const auto t1 = Clock::now();
        printable = printable && scanforge::check_mesh(out).printable;
        const auto t2 = Clock::now();
        bytes = scanforge::encode_mesh(out, scanforge::MeshFormat::stl).size();
        st.add(t0, t1, t2, Clock::now());
      }
      std::printf("extract_micro finish (median ms): transform %.2f check %.2f encode_stl %.2f (%zu bytes, %s)\n",
                  st.median_ms(0), st.median_ms(1), st.median_ms(2), bytes, printable ? "printable" : "NOT PRINTABLE");
    }
    if (!dump.empty()) {
      std::ofstream out(dump, std::ios::binary);
      out.write(reinterpret_cast<const char*>(m.positions.data()), std::streamsize(m.positions.size() * 12));
      out.write(reinterpret_cast<const char*>(m.normals.data()), std::streamsize(m.normals.size() * 12));
      out.write(reinterpret_cast<const char*>(m.triangles.data()), std::streamsize(m.triangles.size() * 12));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "extract_micro: %s\n", e.what());
    return 1;
  }
  return 0;
}
