// Record3D EXR export reader on synthetic folders: GL->CV pose conversion, K rescaling from the
// RGB size, frame-id gaps, NaN depth, optional metadata keys and malformed metadata.json.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;
using sftest::fmt_num;

constexpr int kW = 6, kH = 8;  // portrait, like 192x256

std::vector<float> depth_m_pattern(long long id) {
  std::vector<float> v(std::size_t(kW) * kH);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) v[std::size_t(y) * kW + x] = 0.25f + 0.125f * float(id) + 0.0625f * float(x + y);
  v[0] = std::numeric_limits<float>::quiet_NaN();
  v[1] = -1.0f;
  v[2] = std::numeric_limits<float>::infinity();
  return v;
}

struct Record3dFixture {
  std::vector<long long> files = {0, 1, 3};  // id 2 missing from the export
  std::vector<std::vector<double>> poses;    // [qx, qy, qz, qw, tx, ty, tz] per pose index
  std::string extra;                         // extra JSON members, e.g. ,"perFrameIntrinsicCoeffs":...
  bool dwdh = true;
  Record3dFixture() {
    for (int i = 0; i < 4; ++i) poses.push_back({0, 0, 0, 1, 0.01 * i, 0.02 * i, 0.03 * i});
  }
  std::string metadata() const {
    // K column-major at RGB 36x48 (6x the depth size): fx=fy=30, cx=17.5, cy=23.0.
    std::string j = "{\"K\":[30,0,0,0,30,0,17.5,23.0,1],\"w\":36,\"h\":48,";
    if (dwdh) j += "\"dw\":6,\"dh\":8,";
    j += "\"fps\":60,\"poses\":[";
    for (std::size_t i = 0; i < poses.size(); ++i) {
      j += i ? ",[" : "[";
      for (std::size_t k = 0; k < poses[i].size(); ++k) j += (k ? "," : "") + fmt_num(poses[i][k]);
      j += "]";
    }
    j += "],\"frameTimestamps\":[0,0.5,1.0,1.5]" + extra + "}";
    return j;
  }
  void write(const std::filesystem::path& root) const {
    for (long long id : files) {
      sftest::ExrSpec s;
      s.width = kW;
      s.height = kH;
      s.type = Imf::FLOAT;
      sftest::write_exr_reference(root / "depth" / (std::to_string(id) + ".exr"), s, depth_m_pattern(id));
    }
    sftest::write_text(root / "metadata.json", metadata());
  }
};

Vec3d col(const Mat3d& R, int c) { return {R.m[0][c], R.m[1][c], R.m[2][c]}; }

TEST(Record3d, ReadsFramesWithGapsRescaledKAndInvalidDepth) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "record3d");
  EXPECT_EQ(info.frames_listed, 3u);
  EXPECT_EQ(info.frames_usable, 3u);
  EXPECT_FALSE(info.has_confidence);
  EXPECT_FALSE(info.world_up.has_value());
  EXPECT_EQ(info.depth_width, kW);
  EXPECT_EQ(info.depth_height, kH);

  Frame f;
  const char* names[] = {"0", "1", "3"};
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(src->next(f));
    const long long id = fx.files[std::size_t(i)];
    EXPECT_EQ(f.name, names[i]);
    EXPECT_EQ(f.width, kW);
    EXPECT_EQ(f.height, kH);
    EXPECT_DOUBLE_EQ(f.K.fx, 30.0 * kW / 36.0);
    EXPECT_DOUBLE_EQ(f.K.fy, 30.0 * kH / 48.0);
    EXPECT_DOUBLE_EQ(f.K.cx, 17.5 * kW / 36.0);
    EXPECT_DOUBLE_EQ(f.K.cy, 23.0 * kH / 48.0);
    EXPECT_TRUE(f.confidence.empty());
    EXPECT_DOUBLE_EQ(f.timestamp_s, 0.5 * double(id));
    // Pose index = file number (file 3 -> poses[3]), never the listing position.
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.x, 0.01 * double(id));
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.z, 0.03 * double(id));
    auto expect = depth_m_pattern(id);
    ASSERT_EQ(f.depth_m.size(), expect.size());
    EXPECT_EQ(f.depth_m[0], 0.0f);  // NaN
    EXPECT_EQ(f.depth_m[1], 0.0f);  // negative
    EXPECT_EQ(f.depth_m[2], 0.0f);  // inf
    for (std::size_t k = 3; k < expect.size(); ++k) EXPECT_EQ(f.depth_m[k], expect[k]);
  }
  EXPECT_FALSE(src->next(f));
}

TEST(Record3d, GlPosesBecomeCvPoses) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.files = {0, 1};
  // Pose 0: identity GL camera, looking down world -Z with +Y up.
  // Pose 1: GL camera rotated 90 degrees about world +Y: it looks down world -X.
  const double s = std::sqrt(0.5);
  fx.poses = {{0, 0, 0, 1, 0, 0, 0}, {0, s, 0, s, 1, 2, 3}};
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  {
    const Mat3d& R = f.T_world_camera.R;
    Vec3d z = col(R, 2), y = col(R, 1), x = col(R, 0);
    EXPECT_NEAR(z.z, -1.0, 1e-12);  // CV +Z (forward) is world -Z
    EXPECT_NEAR(y.y, -1.0, 1e-12);  // CV +Y (down) is world -Y
    EXPECT_NEAR(x.x, 1.0, 1e-12);   // x unchanged
    // A point 2 m in front of the camera lands 2 m down world -Z.
    Vec3d p = f.T_world_camera * Vec3d{0, 0, 2};
    EXPECT_NEAR(p.z, -2.0, 1e-12);
  }
  ASSERT_TRUE(src->next(f));
  {
    const Mat3d& R = f.T_world_camera.R;
    EXPECT_NEAR(col(R, 2).x, -1.0, 1e-12);  // forward = world -X
    EXPECT_NEAR(col(R, 1).y, -1.0, 1e-12);  // down = world -Y
    EXPECT_NEAR(f.T_world_camera.t.x, 1.0, 1e-12);
    EXPECT_NEAR(f.T_world_camera.t.y, 2.0, 1e-12);
    EXPECT_NEAR(f.T_world_camera.t.z, 3.0, 1e-12);
    // Independent recomputation: R_cv = R_gl * diag(1, -1, -1).
    Mat3d Rgl = quat_to_matrix(0, s, 0, s);
    for (int r = 0; r < 3; ++r) {
      EXPECT_NEAR(R.m[r][0], Rgl.m[r][0], 1e-12);
      EXPECT_NEAR(R.m[r][1], -Rgl.m[r][1], 1e-12);
      EXPECT_NEAR(R.m[r][2], -Rgl.m[r][2], 1e-12);
    }
  }
}

TEST(Record3d, PerFrameIntrinsicsAndMissingPoseAndIdentityFirstPose) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.files = {0, 1, 3, 7};  // poses has 4 entries: file 7 has none
  fx.poses[0] = {0, 0, 0, 1, 0, 0, 0};  // single identity first pose: valid
  fx.extra = ",\"perFrameIntrinsicCoeffs\":[[36,36,18,24],[42,42,18,24],[30,30,17.5,23],[30,30,17.5,23]]";
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_listed, 4u);
  EXPECT_EQ(src->info().frames_usable, 3u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::missing_pose), 1u);
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.name, "0");
  EXPECT_DOUBLE_EQ(f.K.fx, 36.0 / 6.0);
  EXPECT_DOUBLE_EQ(f.K.cy, 24.0 / 6.0);
  ASSERT_TRUE(src->next(f));
  EXPECT_DOUBLE_EQ(f.K.fx, 42.0 / 6.0);
}

TEST(Record3d, NullOrNonRigidPosesAreSkipped) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.files = {0, 1, 2, 3};
  fx.poses[1] = {0, 0, 0, 1, std::nan(""), 0, 0};  // written as JSON null
  fx.poses[2] = {0.5, 0.5, 0.5, 0.6, 0, 0, 0};     // |q| = 1.1
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_finite_pose), 1u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_rigid_rotation), 1u);
  EXPECT_EQ(src->info().frames_usable, 2u);
}

TEST(Record3d, MalformedMetadataNamesTheFileAndKey) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.write(dir.path());
  const auto meta = dir / "metadata.json";
  const std::string m = meta.string();
  auto open = [&] { open_capture(dir.path()); };

  std::filesystem::remove(meta);
  expect_error(open, ErrorKind::invalid_input, {m, "not found"});
  sftest::write_text(meta, "{\"K\": [1, 2,\n  3,, 4]}");
  expect_error(open, ErrorKind::invalid_input, {m, "invalid JSON", "line 2"});
  sftest::write_text(meta, "[1, 2, 3]");
  expect_error(open, ErrorKind::invalid_input, {m, "object"});
  sftest::write_text(meta, "{\"w\":36,\"h\":48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {m, "\"K\""});
  sftest::write_text(meta, "{\"K\":\"30,0,0\",\"w\":36,\"h\":48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {m, "\"K\"", "9 numbers"});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":\"36\",\"h\":48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {m, "\"w\"", "positive integer"});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":-48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {m, "\"h\""});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"poses\":{}}");
  expect_error(open, ErrorKind::invalid_input, {m, "\"poses\""});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"poses\":[[0,0,0,1,0,0]]}");
  expect_error(open, ErrorKind::invalid_input, {m, "poses[0]", "7 numbers"});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"poses\":[[0,0,0,\"1\",0,0,0]]}");
  expect_error(open, ErrorKind::invalid_input, {m, "poses[0]"});
  sftest::write_text(meta, "{\"K\":[30,0,17.5,0,30,23,0,0,1],\"w\":36,\"h\":48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {m, "column-major"});
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"poses\":[],\"frameTimestamps\":3}");
  expect_error(open, ErrorKind::invalid_input, {m, "frameTimestamps"});
  // Empty pose list: every frame lacks a pose.
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"poses\":[]}");
  expect_error(open, ErrorKind::invalid_input, {dir.path().string(), "no usable frame", "3 frames listed", "missing_pose: 3"});
  // dw/dh that disagree with the images.
  sftest::write_text(meta, "{\"K\":[30,0,0,0,30,0,17.5,23,1],\"w\":36,\"h\":48,\"dw\":8,\"dh\":6,"
                           "\"poses\":[[0,0,0,1,0,0,0]]}");
  expect_error(open, ErrorKind::invalid_input, {"0.exr", "wrong image size", "6x8", m});
}

TEST(Record3d, JsonNestingIsLimited) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.extra = ",\"deep\":" + std::string(200, '[') + std::string(200, ']');
  fx.write(dir.path());
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::limit_exceeded, {"metadata.json", "max_json_depth"});
  // The same file passes when the limit allows it, and a normal file passes a small limit.
  CaptureOptions o;
  o.limits.max_json_depth = 300;
  EXPECT_EQ(open_capture(dir.path(), o)->info().frames_usable, 3u);
  fx.extra.clear();
  fx.write(dir.path());
  o.limits.max_json_depth = 3;
  EXPECT_EQ(open_capture(dir.path(), o)->info().frames_usable, 3u);
  o.limits.max_json_depth = 2;
  expect_error([&] { open_capture(dir.path(), o); }, ErrorKind::limit_exceeded, {"max_json_depth"});
}

TEST(Record3d, CorruptExrIsReportedByNextNamingTheFile) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  fx.write(dir.path());
  const auto p = dir / "depth/1.exr";
  const std::string bytes = sftest::read_bytes(p);
  sftest::write_bytes(p, bytes.substr(0, bytes.size() - 20));
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input, {p.string(), "EXR"});
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.name, "3");
}

TEST(Record3d, ColourOnlyExportHasNoDepth) {
  sftest::TempDir dir("sf-r3d");
  Record3dFixture fx;
  sftest::write_text(dir / "metadata.json", fx.metadata());
  sftest::write_text(dir / "rgb/0.jpg", "jpeg");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string(), "this capture has no depth maps"});
}

}  // namespace
