// Typed JSON member access for the camera-JSON readers (Polycam, 3D Scanner App).
#include "capture/json_fields.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "capture/json_limited.hpp"
#include "scanforge/error.hpp"

namespace scanforge::capture_detail::json_fields {
namespace {

[[noreturn]] void bad_member(const fs::path& path, const char* key, const std::string& expected) {
  throw Error(ErrorKind::invalid_input, path.string() + ": key \"" + key + "\" must be " + expected);
}

}  // namespace

json parse_object(std::string_view text, const fs::path& path, const Limits& limits) {
  json j = parse_json_limited(text, path, limits);
  if (!j.is_object()) throw Error(ErrorKind::invalid_input, path.string() + ": expected a JSON object at the top level");
  return j;
}

const json& member(const json& obj, const char* key, const fs::path& path, const char* needs) {
  auto it = obj.find(key);
  if (it == obj.end())
    throw Error(ErrorKind::invalid_input, path.string() + ": missing key \"" + key + "\" (" + needs + ")");
  return *it;
}

double positive_number(const json& obj, const char* key, const fs::path& path, const char* needs) {
  const json& v = member(obj, key, path, needs);
  const double d = v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
  if (!(d > 0) || !std::isfinite(d)) bad_member(path, key, "a positive finite number");
  return d;
}

int image_side(const json& obj, const char* key, const fs::path& path, const char* needs, const Limits& limits) {
  const json& v = member(obj, key, path, needs);
  const double d = v.is_number() ? v.get<double>() : 0.0;
  if (!(d >= 1) || d != std::floor(d) || d > double(limits.max_image_side))
    bad_member(path, key, "a positive integer of at most " + std::to_string(limits.max_image_side) + " (pixels)");
  return int(d);
}

double pose_number(const json& obj, const char* key, const fs::path& path, const char* needs) {
  const json& v = member(obj, key, path, needs);
  if (v.is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (!v.is_number()) bad_member(path, key, "a number");
  return v.get<double>();
}

std::vector<double> number_array(const json& obj, const char* key, std::size_t count, const char* what,
                                 const fs::path& path, const char* needs, bool null_is_nan) {
  const json& a = member(obj, key, path, needs);
  const std::string expected = "an array of " + std::to_string(count) + " numbers (" + what + ")";
  if (!a.is_array()) bad_member(path, key, expected + ", found " + std::string(a.type_name()));
  if (a.size() != count) bad_member(path, key, expected + ", found " + std::to_string(a.size()) + " values");
  std::vector<double> out(count);
  for (std::size_t i = 0; i < count; ++i) {
    if (null_is_nan && a[i].is_null()) {
      out[i] = std::numeric_limits<double>::quiet_NaN();
    } else if (a[i].is_number()) {
      out[i] = a[i].get<double>();
    } else {
      bad_member(path, key, expected + "; value " + std::to_string(i) + " is " + std::string(a[i].type_name()));
    }
  }
  return out;
}

}  // namespace scanforge::capture_detail::json_fields
