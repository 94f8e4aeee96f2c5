// Saved volumes (scanforge mesh V.npy): the .npy bytes, optionally followed by the sidecar JSON
// after a line "#SIDECAR#" (seeds are written that way); without one a valid sidecar is used.
#include <cmath>

#include "fuzz/fuzz_common.hpp"
#include "volume/volume_npy_internal.hpp"

using namespace scanforge;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = [] {
    Limits l = default_limits();
    l.max_volume_bytes = std::size_t(64) << 20;  // the limit path is reachable; 2 GB is the fuzz RSS cap
    return l;
  }();
  std::string_view all = sffuzz::as_text(data, size), npy = all,
                   sidecar = R"({"format": "scanforge-tsdf-1", "origin_m": [0, 0, 0], "voxel_size_m": 0.002})";
  const std::size_t cut = all.rfind("#SIDECAR#");
  if (cut != std::string_view::npos) {
    npy = all.substr(0, cut);
    sidecar = all.substr(cut + 9);
  }
  const std::string name = "fuzz/volume.npy";
  sffuzz::run_parser(name.substr(0, name.size() - 4), [&] {  // errors name volume.npy or volume.json
    TsdfVolume v = volume_detail::decode_volume(npy, sidecar, name, limits);
    const VolumeGeometry& g = v.geometry();
    if (v.size() != g.voxel_count() || !(g.voxel_size_m > 0) || !std::isfinite(g.origin_m.x))
      sffuzz::finding("loaded volume is inconsistent", name);
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v.data()[i].tsdf) || !(v.data()[i].weight >= 0))
        sffuzz::finding("loaded volume holds a bad voxel", name);
  });
  return 0;
}
