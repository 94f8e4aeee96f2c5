#pragma once
// JSON from outside, parsed with the nesting-depth limit (Limits::max_json_depth): a hostile
// file can neither exhaust the stack nor be half-understood. Errors name the file.
#include <filesystem>
#include <string_view>

#include <nlohmann/json.hpp>

#include "scanforge/limits.hpp"

namespace scanforge::capture_detail {
nlohmann::json parse_json_limited(std::string_view text, const std::filesystem::path& path, const Limits& limits);
}  // namespace scanforge::capture_detail
