#pragma once
// Typed access to the members of a capture app's JSON file. Every failure is one line naming
// the file and the key, so that a user can open the file and find the problem; the parse itself
// goes through parse_json_limited (nesting limit, syntax errors naming the file).
#include <cstddef>
#include <filesystem>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "scanforge/limits.hpp"

namespace scanforge::capture_detail::json_fields {
namespace fs = std::filesystem;
using nlohmann::json;

/// The top-level object of `text` (Error naming the file when it is not valid JSON or no object).
json parse_object(std::string_view text, const fs::path& path, const Limits& limits);
/// obj[key]; Error naming the file and the key when it is absent. `needs` says what the file
/// must hold, e.g. "a Polycam camera needs fx, fy, cx, cy, width, height and t_00 .. t_23".
const json& member(const json& obj, const char* key, const fs::path& path, const char* needs);
/// A finite number > 0 (focal lengths, principal points).
double positive_number(const json& obj, const char* key, const fs::path& path, const char* needs);
/// An integer in [1, limits.max_image_side] (image sizes).
int image_side(const json& obj, const char* key, const fs::path& path, const char* needs, const Limits& limits);
/// A pose entry: a number, or NaN for JSON null (JSON has no NaN literal; the pose is then
/// skipped as non-finite, like every other reader's non-finite poses).
double pose_number(const json& obj, const char* key, const fs::path& path, const char* needs);
/// An array of exactly `count` numbers (JSON null -> NaN when `null_is_nan`, else an error).
/// `what` describes it, e.g. "a 3x3 matrix, row-major".
std::vector<double> number_array(const json& obj, const char* key, std::size_t count, const char* what,
                                 const fs::path& path, const char* needs, bool null_is_nan);

}  // namespace scanforge::capture_detail::json_fields
