#pragma once
/// \file compare.hpp
/// Symmetric surface distance between two triangle meshes (`scanforge compare`): each surface
/// is sampled uniformly by area, and every sample's exact distance to the other surface (the
/// closest point on any triangle, through a BVH) is measured. From the two sets of distances:
/// mean, RMS, median, 95th percentile and maximum each way, plus precision (share of the
/// mesh's samples within t of the reference) and completeness (share of the reference's
/// samples within t of the mesh) at a few thresholds t. Deterministic for a seed and any
/// thread count. Both meshes must be in the same frame and units.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "scanforge/geometry.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge {

struct CompareOptions {
  std::size_t samples = 200000;          ///< samples per surface (area-weighted); at least 100
  std::uint64_t seed = 1;
  std::vector<double> thresholds = {0.001, 0.002, 0.005};  ///< in mesh units (metres: 1, 2, 5 mm)
  /// When set, only samples inside this box count, on both surfaces (distances are still
  /// measured to the whole other surface). Used to leave out a part neither side should be
  /// judged on, such as the cut base of a reconstruction standing on a table.
  std::optional<Box3d> clip_box;
  /// Optional: the part of the reference that could be observed at all (e.g. the simulator's
  /// ground_truth_visible.ply). When given, completeness is also reported over samples of this
  /// surface ("visible"), still measured against the mesh.
  std::optional<Mesh> visible_reference;
};

/// Distances from the samples of one surface to the other surface.
struct DistanceStats {
  std::size_t samples = 0;   ///< samples that counted (inside the clip box)
  double area = 0;           ///< area of the sampled surface inside the clip box (units^2, estimated)
  double mean = 0, rms = 0, median = 0, p95 = 0, max = 0;
  /// Mean signed distance: positive where the sample lies outside the other surface (on the
  /// side its closest triangle's normal points to). Shows a systematic bias (swelling or
  /// shrinking) that the unsigned mean hides. Approximate near edges and vertices.
  double signed_mean = 0;
  std::vector<double> within;  ///< share of samples within thresholds[i] of the other surface
};

struct CompareReport {
  std::vector<double> thresholds;
  DistanceStats mesh_to_reference;      ///< accuracy: how far the mesh is from the truth
  DistanceStats reference_to_mesh;      ///< how far the truth is from the mesh
  std::optional<DistanceStats> visible_reference_to_mesh;  ///< over visible_reference only
  /// With a visible reference: mesh -> reference over the mesh samples whose closest
  /// reference point lies on the visible reference, i.e. the accuracy of the surface the
  /// capture measured. The rest of the mesh faces parts of the truth no depth ray ever hit (an
  /// object's underside), where the surface is placed by the unobserved-space policy.
  std::optional<DistanceStats> observed_mesh_to_reference;
  double chamfer = 0;                   ///< (mean each way) / 2
  double hausdorff = 0;                 ///< largest sampled distance either way
  std::vector<double> precision;        ///< = mesh_to_reference.within
  std::vector<double> completeness;     ///< = reference_to_mesh.within
  std::vector<double> completeness_visible;  ///< = visible_reference_to_mesh->within, or empty
  std::vector<double> fscore;           ///< harmonic mean of precision and completeness
  std::size_t samples_requested = 0;
  std::uint64_t seed = 0;
  /// JSON; distances are written in millimetres (`*_mm`) assuming metre input, shares in [0, 1].
  std::string to_json() const;
};

/// Throws Error(invalid_input) when a mesh has no triangle of positive area, or when the clip
/// box leaves no sample of a surface.
CompareReport compare_meshes(const Mesh& mesh, const Mesh& reference, const CompareOptions& options = {});

/// Area-weighted uniform samples of a mesh's surface, deterministic for (seed, stream): the
/// building block of compare_meshes, exposed for tests and tools.
std::vector<Vec3d> sample_surface(const Mesh& mesh, std::size_t count, std::uint64_t seed,
                                  std::uint64_t stream = 0, std::vector<std::uint32_t>* triangle_of = nullptr);

}  // namespace scanforge
