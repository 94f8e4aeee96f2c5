// What every per-frame-file format (Polycam, 3D Scanner App, ARKitScenes) must give for the same
// known scene: its layout name, every frame back-projecting onto the plane (depth units, K
// rescaled from the size it is stated at, pose matrix order, GL->CV axes, world-to-camera
// inverted), the frame names and times, the camera centres, and confidence normalised to 0/1/2
// (Polycam writes 0/127/255, the others 0/1/2).
#include <gtest/gtest.h>

#include "capture/scene_fixtures.hpp"

namespace {
using namespace scanforge;
namespace scene = sftest::scene;

template <class Fixture>
class SceneFormat : public ::testing::Test {};
struct LayoutName {
  template <class Fixture>
  static std::string GetName(int) {
    return Fixture::kLayout;
  }
};
using Formats = ::testing::Types<scene::PolycamFixture, scene::Scanner3dFixture, scene::ArkitScenesFixture>;
TYPED_TEST_SUITE(SceneFormat, Formats, LayoutName);

TYPED_TEST(SceneFormat, FramesBackProjectOntoTheSceneWithNormalisedConfidence) {
  scene::Written<TypeParam> written(std::string("sf-") + TypeParam::kLayout);
  auto& [dir, fx] = written;
  auto src = scene::open_scene(dir.path(), TypeParam::kLayout, TypeParam::kGravityUp, fx.T, fx.depth_K());
  scene::each_frame(*src, fx.T.size(), [&](const Frame& f, std::size_t i) {
    EXPECT_EQ(f.name, fx.frame_name(i));
    EXPECT_DOUBLE_EQ(f.timestamp_s, fx.frame_time(i));
    scene::expect_confidence(f, i);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(f.T_world_camera.t[k], fx.T[i].t[k], 1e-9) << "camera centre " << k;
  });
}

}  // namespace
