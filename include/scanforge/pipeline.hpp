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
#include "scanforge/color.hpp"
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
  FrameRefineOptions refine;                ///< per-frame pose refinement / outlier rejection
  /// Outlier rejection (a second fusion pass, see FrameRefineOptions) overrides refine's
  /// setting when set. Unset = automatic: on for object scans (a box is given), off when the
  /// volume spans the whole capture (room scans), where the second pass's ray marching costs
  /// minutes while the heavy depth tail matters far less at centimetre voxels.
  std::optional<bool> reject_outliers;
  /// Colour the mesh's vertices from the capture's colour images (scanforge/color.hpp): needs a
  /// .ply or .obj output and a capture with colour images, both checked before any work.
  bool color = false;
  ColorOptions color_options;               ///< surface_tolerance_m 0 = max(3 voxels, 6 mm)
  Limits limits = default_limits();
};

/// Everything the closing summary and --report JSON hold.
struct ReconstructReport {
  CaptureInfo capture;
  std::size_t frames_read = 0, frames_integrated = 0;
  std::map<std::string, std::size_t> frames_skipped;  ///< reason -> count
  std::map<std::string, std::string> first_skipped;   ///< reason -> name of the first frame it skipped
  VolumeGeometry volume;
  std::size_t volume_bytes = 0;
  ExtractStats extraction;
  std::size_t triangles = 0, vertices = 0;
  std::map<std::string, double> stage_seconds;        ///< "bounds", "integrate", "extract", "write"
  std::string device;          ///< integration device
  std::string extract_device;  ///< extraction device
  std::filesystem::path output;
  std::map<std::string, double> refinement;           ///< figures of the refine step, when on
  bool outlier_rejection = false;                     ///< whether the second, rejecting pass ran
  std::optional<ColorStats> color;                    ///< when the mesh was coloured
  std::string to_json() const;
};

ReconstructReport reconstruct(const ReconstructOptions& options, const ProgressFn& progress = {});

/// The transform from the capture's world (metres) to the printer frame (millimetres, +Z up,
/// resting on z = 0, centred on x = y = 0) for a mesh, given the world's up direction.
Rigid3d printer_transform(const Mesh& mesh_world, const Vec3d& world_up);

}  // namespace scanforge

namespace scanforge {

/// Options of the finish step shared by reconstruct, mesh and the scan session.
struct FinishOptions {
  std::filesystem::path output;     ///< .stl, .obj or .ply
  /// With extraction.vertex_evidence the written mesh is coloured by it (evidence_color; a .ply
  /// or .obj output, else Error(invalid_input) before the extraction).
  ExtractParams extraction;
  Device device = Device::auto_select;
  bool world_frame = false;         ///< metres in the capture's world frame instead of printer mm
  /// The volume's pose in the capture's world: mesh_world = T_world_volume * mesh_volume.
  /// Identity for volumes that are axis-aligned in the world (reconstruct); the scan session's
  /// box is aligned with the support plane instead.
  Rigid3d T_world_volume = Rigid3d::identity();
  Vec3d up_in_volume{0, 1, 0};      ///< "up" in volume coordinates, for the printer frame
  bool verify = true;               ///< re-check the final (float, file-unit) mesh before writing
  /// When set, called once the extraction is done, before the mesh is transformed, checked and
  /// written; finish_volume does not touch the volume after it, so a caller that owns the volume
  /// can free it there. The finish then never holds the volume and the written mesh's check at
  /// the same time: its peak memory is the larger of the two, not their sum.
  std::function<void()> release_volume;
  /// When set, gives the extracted mesh its vertex colours (Mesh::colors; positions in volume
  /// coordinates, T_world_volume maps them into the world) before it is transformed, checked
  /// and written: the output must then be .ply or .obj. Runs after release_volume. Typically
  /// color_mesh_from_capture over the capture the volume was fused from.
  using ColorFn = std::function<ColorStats(Mesh& mesh_volume, const Rigid3d& T_world_volume)>;
  ColorFn color;
  /// When set, called with ("extract", 0) before the extraction and ("extract", 1) after it,
  /// then ("write", 0) and ("write", 1) around the write (colour reports its own stage).
  ProgressFn progress;
};

struct FinishReport {
  ExtractStats extraction;
  std::size_t vertices = 0, triangles = 0;
  double extract_s = 0, color_s = 0, write_s = 0;
  std::string device;
  std::optional<ColorStats> color;  ///< what FinishOptions::color reported, when set
};

/// The format of an output mesh path (mesh_format_from_path), refused with Error(invalid_input)
/// when it cannot hold what is asked for: vertex colours (extraction.vertex_evidence, or
/// `colors` from the images) need .ply or .obj, and the two kinds of colour exclude each other.
/// Every command checks it before any work, so a scan is not fused only to fail at the write.
MeshFormat output_mesh_format(const std::filesystem::path& output, const ExtractParams& extraction,
                              bool colors = false);

/// Volume -> closed mesh -> file (atomic). Throws no_surface, io, or internal (if the final
/// check finds a defect, nothing is written). options.release_volume, when set, is called once
/// the extraction succeeded (not when it throws).
FinishReport finish_volume(const TsdfVolume& volume, const FinishOptions& options);

struct RemeshOptions {
  std::filesystem::path volume;     ///< saved .npy (with its .json sidecar)
  FinishOptions finish;
  Limits limits = default_limits();
};
/// `scanforge mesh`: re-extracts a saved volume.
FinishReport remesh(const RemeshOptions& options);

}  // namespace scanforge
