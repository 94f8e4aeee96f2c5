#pragma once
/// \file pipeline.hpp
/// The whole reconstruction: capture -> box -> TSDF integration -> extraction -> file.
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "scanforge/capture.hpp"
#include "scanforge/device.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge {

/// Called with a stage name ("bounds", "integrate", "extract", "write") and progress in [0, 1].
using ProgressFn = std::function<void(const std::string& stage, double fraction)>;

struct ReconstructOptions {
  std::filesystem::path input;
  std::filesystem::path output;             ///< .stl, .obj or .ply
  double voxel_size_m = 0.002;
  double truncation_m = 0;                  ///< 0 = 4 voxels
  std::optional<Box3d> box;                 ///< world frame, metres; empty = observed bounds
  IntegrationParams integration;            ///< truncation_m is overwritten from above
  ExtractParams extraction;
  Device device = Device::auto_select;
  bool world_frame = false;                 ///< write metres in the capture's world frame
  std::filesystem::path save_volume;        ///< optional .npy
  Limits limits = default_limits();
};

/// Everything the closing summary and --report JSON hold.
struct ReconstructReport {
  CaptureInfo capture;
  std::size_t frames_read = 0, frames_integrated = 0;
  std::map<std::string, std::size_t> frames_skipped;  ///< reason -> count
  VolumeGeometry volume;
  std::size_t volume_bytes = 0;
  ExtractStats extraction;
  std::size_t triangles = 0, vertices = 0;
  std::map<std::string, double> stage_seconds;        ///< "bounds", "integrate", "extract", "write"
  std::string device;
  std::filesystem::path output;
  std::string to_json() const;
};

ReconstructReport reconstruct(const ReconstructOptions& options, const ProgressFn& progress = {});

/// The transform from the capture's world (metres) to the printer frame (millimetres, +Z up,
/// resting on z = 0, centred on x = y = 0) for a mesh, given the world's up direction.
Rigid3d printer_transform(const Mesh& mesh_world, const Vec3d& world_up);

}  // namespace scanforge
