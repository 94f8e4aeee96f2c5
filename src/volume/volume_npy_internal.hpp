#pragma once
// In-memory decoding of a saved volume (.npy bytes + sidecar JSON text): the same checks as
// load_volume, without the file system. The fuzzing entry point.
#include <filesystem>
#include <string_view>

#include "scanforge/volume.hpp"

namespace scanforge::volume_detail {

/// `npy_path` names the files in messages (the sidecar is npy_path with extension .json).
TsdfVolume decode_volume(std::string_view npy, std::string_view sidecar_json, const std::filesystem::path& npy_path,
                         const Limits& limits);

}  // namespace scanforge::volume_detail
