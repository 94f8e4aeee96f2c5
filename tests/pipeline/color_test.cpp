// Vertex colours from a capture's colour images (reconstruct --color), against a known answer:
// `simulate --color` paints every surface point with a known function of its position
// (simulated_color), so each output vertex (in the world frame) has an expected colour.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "common/test_util.hpp"
#include "image/image_io.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/color.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"
#include "scanforge/simulate.hpp"

namespace {

using namespace scanforge;
namespace fs = std::filesystem;

struct SimCapture {
  fs::path dir;
  SimulateReport truth;
};

SimCapture simulated(const sftest::TempDir& tmp, const std::string& name, bool color, int frames = 60,
                     double pose_noise = 0) {
  SimulateOptions o;
  o.frames = frames;
  o.seed = 5;
  o.size_m = 0.2;
  o.color = color;
  o.pose_noise_scale = pose_noise;
  SimCapture c;
  c.dir = tmp / name;
  c.truth = simulate_capture(read_mesh(sftest::source_dir() / "data" / "spot.obj"), c.dir, o);
  return c;
}

ReconstructOptions colour_options(const SimCapture& c, const fs::path& out) {
  ReconstructOptions o;
  o.input = c.dir;
  o.output = out;
  o.box = c.truth.suggested_box;
  o.world_frame = true;
  o.color = true;
  o.reject_outliers = false;  // colour does not depend on it; keeps the test fast
  o.device = Device::cpu;
  return o;
}

struct Errors {
  double mean = 0, p95 = 0;
};

/// Per-channel absolute error of the vertex colours against `expected(position)`, over all
/// channels of all vertices: mean and 95th percentile (8-bit levels).
template <class F>
Errors colour_errors(const Mesh& m, F expected, const std::vector<std::uint8_t>* only = nullptr, bool want = true) {
  std::vector<double> e;
  e.reserve(m.positions.size() * 3);
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    if (only && bool((*only)[i]) != want) continue;
    const std::array<double, 3> want = expected(to_d(m.positions[i]));
    for (int k = 0; k < 3; ++k) e.push_back(std::abs(double(m.colors[i][k]) - want[k]));
  }
  Errors r;
  if (e.empty()) return r;
  for (double x : e) r.mean += x;
  r.mean /= double(e.size());
  std::nth_element(e.begin(), e.begin() + std::ptrdiff_t(e.size() * 95 / 100), e.end());
  r.p95 = e[e.size() * 95 / 100];
  return r;
}

using sftest::error_of;

TEST(Color, SimulatedColoursAreRecoveredAtEveryVertex) {
  sftest::TempDir tmp("color");
  const SimCapture c = simulated(tmp, "cap", true);
  {
    const auto cap = open_capture(c.dir);
    EXPECT_EQ(cap->info().frames_with_color, cap->info().frames_usable);
  }
  for (const char* ext : {".ply", ".obj"}) {
    SCOPED_TRACE(ext);
    const fs::path out = tmp / (std::string("spot") + ext);
    const ReconstructReport r = reconstruct(colour_options(c, out));
    ASSERT_TRUE(r.color.has_value());
    EXPECT_EQ(r.color->frames_with_color, 60u);
    EXPECT_GT(r.color->frames_used, 50u);
    EXPECT_GT(double(r.color->vertices_seen), 0.6 * double(r.color->vertices));
    EXPECT_EQ(r.color->vertices_seen + r.color->vertices_filled + r.color->vertices_default, r.color->vertices);

    const Mesh m = read_mesh(out);
    ASSERT_EQ(m.colors.size(), m.positions.size());
    const Box3d box = c.truth.object_box_world;
    ASSERT_EQ(r.color->vertex_seen.size(), m.positions.size());
    const auto truth = [&](Vec3d p) { return simulated_color(p, box); };
    const Errors right = colour_errors(m, truth);
    const Errors seen = colour_errors(m, truth, &r.color->vertex_seen, true);
    const Errors filled = colour_errors(m, truth, &r.color->vertex_seen, false);
    std::printf("colour error (8-bit levels, mean / p95): all %.2f / %.2f, seen %.2f / %.2f, filled %.2f / %.2f\n",
                right.mean, right.p95, seen.mean, seen.p95, filled.mean, filled.p95);
    // Misregistered colour (the image's axes swapped, the colour camera's scale off) moves the
    // samples across the gradient: check that the measure would see it.
    const Errors swapped = colour_errors(m, [&](Vec3d p) {
      auto v = simulated_color(p, box);
      std::swap(v[0], v[2]);
      return v;
    });
    // Vertices the images saw: within a few levels (the gradient spans 255 levels over 11-20
    // cm, so 5 levels is 2-4 mm of misplacement).
    EXPECT_LT(seen.mean, 5.0);
    EXPECT_LT(seen.p95, 20.0);
    EXPECT_GT(swapped.mean, 4 * seen.mean);
    // Vertices no image saw (the feet's soles, the belly) take their neighbours' colours: a
    // guess, but a better one than a flat grey.
    const Errors grey = colour_errors(m, [&](Vec3d) { return std::array<double, 3>{190, 190, 190}; },
                                      &r.color->vertex_seen, false);
    EXPECT_LT(filled.mean, 0.5 * grey.mean);
    EXPECT_LT(right.mean, 10.0);
  }
}

TEST(Color, ColourNeedsAFormatThatStoresItAndACaptureThatHasIt) {
  sftest::TempDir tmp("colorerr");
  const SimCapture plain = simulated(tmp, "plain", false, 8);
  // No colour images: refused before any work, naming the folder; nothing written.
  ReconstructOptions o = colour_options(plain, tmp / "out.ply");
  std::string msg = error_of([&] { reconstruct(o); });
  EXPECT_NE(msg.find(plain.dir.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("no colour images"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(tmp / "out.ply"));
  // A Stray capture with its rgb.mp4 only: the message says how to extract the frames.
  std::ofstream(plain.dir / "rgb.mp4") << "not really a video";
  msg = error_of([&] { reconstruct(o); });
  EXPECT_NE(msg.find("ffmpeg"), std::string::npos) << msg;
  EXPECT_NE(msg.find("rgb.mp4"), std::string::npos) << msg;
  // STL stores no colour; evidence colours and image colours exclude each other.
  const SimCapture c = simulated(tmp, "col", true, 8);
  ReconstructOptions stl = colour_options(c, tmp / "out.stl");
  msg = error_of([&] { reconstruct(stl); });
  EXPECT_NE(msg.find("out.stl: vertex colours need a .ply or .obj"), std::string::npos) << msg;
  ReconstructOptions both = colour_options(c, tmp / "both.ply");
  both.extraction.vertex_evidence = true;
  msg = error_of([&] { reconstruct(both); });
  EXPECT_NE(msg.find("choose one"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(tmp / "out.stl"));
  EXPECT_FALSE(fs::exists(tmp / "both.ply"));
}

TEST(Color, ACorruptColourImageFailsTheRunNamingItAndWritesNothing) {
  sftest::TempDir tmp("colorbad");
  const SimCapture c = simulated(tmp, "cap", true, 8);
  const fs::path bad = c.dir / "rgb" / "000003.png";
  std::string bytes;
  {
    std::ifstream in(bad, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  std::ofstream(bad, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 2);
  const fs::path out = tmp / "out.ply";
  std::ofstream(out) << "the user's older file";
  const std::string msg = error_of([&] { reconstruct(colour_options(c, out)); });
  EXPECT_NE(msg.find(bad.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("corrupt or truncated PNG"), std::string::npos) << msg;
  std::ifstream in(out);
  std::string kept((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(kept, "the user's older file");
  // A colour image of another aspect ratio than its depth map cannot be registered to it.
  image::ImageRgb8 wide;
  wide.width = 300;
  wide.height = 100;
  wide.pixels.assign(std::size_t(300) * 100, {10, 20, 30});
  std::ofstream(bad, std::ios::binary | std::ios::trunc) << image::encode_png_rgb8(wide);
  const std::string aspect = error_of([&] { reconstruct(colour_options(c, out)); });
  EXPECT_NE(aspect.find(bad.string() + ": wrong image size"), std::string::npos) << aspect;
}

TEST(Color, FramesWithoutAColourImageArePassedOver) {
  sftest::TempDir tmp("colorsome");
  const SimCapture c = simulated(tmp, "cap", true, 8);
  fs::remove(c.dir / "rgb" / "000002.png");
  fs::remove(c.dir / "rgb" / "000005.png");
  const auto src = open_capture(c.dir);
  EXPECT_EQ(src->info().frames_usable, 8u);
  EXPECT_EQ(src->info().frames_with_color, 6u);
  Frame f;
  std::vector<std::string> names;
  while (src->next_with_color(f)) {
    EXPECT_EQ(f.color_path, c.dir / "rgb" / (f.name + ".png"));
    EXPECT_EQ(f.depth_m.size(), std::size_t(f.width) * f.height);
    names.push_back(f.name);
  }
  EXPECT_EQ(names, (std::vector<std::string>{"000000", "000001", "000003", "000004", "000006", "000007"}));
  src->rewind();
  std::size_t with = 0, all = 0;
  while (src->next(f)) ++all, with += !f.color_path.empty();
  EXPECT_EQ(all, 8u);
  EXPECT_EQ(with, 6u);
  const ReconstructReport r = reconstruct(colour_options(c, tmp / "some.ply"));
  ASSERT_TRUE(r.color.has_value());
  EXPECT_EQ(r.color->frames_with_color, 6u);
}

/// Frame::index -> pose of every usable frame of the capture at `dir`.
std::map<std::size_t, Rigid3d> capture_poses(const fs::path& dir) {
  std::map<std::size_t, Rigid3d> poses;
  const auto src = open_capture(dir);
  Frame f;
  while (src->next(f)) poses[f.index] = f.T_world_camera;
  return poses;
}

TEST(Color, GivenPosesReplaceTheCapturesOwn) {
  // A capture whose recorded poses drift (simulate's ARKit drift, doubled); the simulator keeps
  // the true ones in odometry_true.csv. Colouring the true surface with the true poses must
  // beat colouring it with the recorded ones.
  sftest::TempDir tmp("colorposes");
  const SimCapture sim = simulated(tmp, "cap", true, 40, 2.0);
  const fs::path& dir = sim.dir;
  const fs::path true_dir = tmp / "true";
  fs::copy(dir, true_dir, fs::copy_options::recursive);
  fs::copy_file(dir / "odometry_true.csv", true_dir / "odometry.csv", fs::copy_options::overwrite_existing);
  const std::map<std::size_t, Rigid3d> true_poses = capture_poses(true_dir);
  ASSERT_EQ(true_poses.size(), 40u);

  const Mesh surface = read_mesh(dir / "ground_truth.ply");  // world frame, metres
  const auto expected = [&](Vec3d p) { return simulated_color(p, sim.truth.object_box_world); };
  const auto src = open_capture(dir);
  Mesh recorded = surface, given = surface;
  const ColorStats a = color_mesh_from_capture(recorded, Rigid3d::identity(), *src);
  ColorOptions co;
  co.poses = true_poses;
  const ColorStats b = color_mesh_from_capture(given, Rigid3d::identity(), *src, co);
  const Errors ea = colour_errors(recorded, expected, &a.vertex_seen, true);
  const Errors eb = colour_errors(given, expected, &b.vertex_seen, true);
  std::printf("seen %zu -> %zu vertices, colour error of the seen %.2f / %.2f -> %.2f / %.2f\n", a.vertices_seen,
              b.vertices_seen, ea.mean, ea.p95, eb.mean, eb.p95);
  EXPECT_GT(b.vertices_seen, a.vertices_seen);
  EXPECT_LT(eb.mean, 0.75 * ea.mean);
  // A pose given for one frame only (the last, where the drift is largest): the others keep
  // the capture's.
  ColorOptions one;
  one.poses.insert(*true_poses.rbegin());
  Mesh partly = surface;
  const ColorStats c = color_mesh_from_capture(partly, Rigid3d::identity(), *src, one);
  EXPECT_NE(c.vertices_seen, a.vertices_seen);
  EXPECT_LT(c.vertices_seen, b.vertices_seen);
}

TEST(Color, RefinedPosesColourTheMeshTheyFused) {
  // reconstruct --refine-poses fuses the depths with corrected poses; the colour images must be
  // registered with the same poses, or the colours slide off the geometry they were fused into.
  sftest::TempDir tmp("colorrefine");
  const SimCapture c = simulated(tmp, "cap", true, 40, 2.0);
  ReconstructOptions o = colour_options(c, tmp / "refined.ply");
  o.refine.refine_poses = true;
  const ReconstructReport r = reconstruct(o);
  ASSERT_TRUE(r.color.has_value());
  ASSERT_GT(r.refinement.at("poses_refined"), 0.0);
  // The same mesh coloured with the capture's own poses sees fewer of its vertices on the
  // frames' measured surfaces.
  Mesh m = read_mesh(o.output);
  const auto src = open_capture(c.dir);
  const ColorStats own = color_mesh_from_capture(m, Rigid3d::identity(), *src);
  std::printf("vertices seen: fused poses %zu, capture poses %zu of %zu\n", r.color->vertices_seen,
              own.vertices_seen, own.vertices);
  EXPECT_GT(r.color->vertices_seen, own.vertices_seen);
}

TEST(Color, RealRecord3dCaptureTakesItsColourFromTheJpegsItKept) {
  SF_REQUIRE_SHARED(cap, "captures/record3d-door-handle");
  std::size_t jpgs = 0;
  for (const auto& e : fs::directory_iterator(cap / "rgb"))
    if (e.path().extension() == ".jpg" && fs::exists(cap / "depth" / (e.path().stem().string() + ".exr"))) ++jpgs;
  const auto src = open_capture(cap);
  EXPECT_EQ(src->info().frames_with_color, jpgs);
  sftest::TempDir tmp("colorreal");
  ReconstructOptions o;
  o.input = cap;
  o.output = tmp / "door.ply";
  o.voxel_size_m = 0.005;
  o.color = true;
  o.device = Device::cpu;
  const ReconstructReport r = reconstruct(o);
  ASSERT_TRUE(r.color.has_value());
  EXPECT_EQ(r.color->frames_with_color, jpgs);
  EXPECT_GT(r.color->frames_used, jpgs / 2);
  EXPECT_GT(double(r.color->vertices_seen), 0.2 * double(r.color->vertices));
  const Mesh m = read_mesh(o.output);
  ASSERT_EQ(m.colors.size(), m.positions.size());
  // A real scene's colours vary: not one flat colour, not the grey of unseen parts.
  double mean[3] = {0, 0, 0}, var = 0;
  for (const auto& c : m.colors)
    for (int k = 0; k < 3; ++k) mean[k] += c[k];
  for (double& x : mean) x /= double(m.colors.size());
  for (const auto& c : m.colors)
    for (int k = 0; k < 3; ++k) var += (c[k] - mean[k]) * (c[k] - mean[k]);
  EXPECT_GT(std::sqrt(var / (3.0 * double(m.colors.size()))), 5.0);
  EXPECT_TRUE(check_mesh(m).printable);
}

}  // namespace
