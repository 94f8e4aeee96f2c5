#pragma once
// The "color" object of the JSON reports (internal): `reconstruct --report` and the scan
// session's report give the colour pass's figures under the same keys.
#include <nlohmann/json.hpp>

#include "scanforge/color.hpp"

namespace scanforge::color_detail {

inline nlohmann::ordered_json color_stats_json(const ColorStats& c) {
  return {{"frames_with_color", c.frames_with_color},
          {"frames_used", c.frames_used},
          {"vertices_seen", c.vertices_seen},
          {"vertices_filled", c.vertices_filled},
          {"vertices_default", c.vertices_default},
          {"seen_share", c.vertices ? double(c.vertices_seen) / double(c.vertices) : 0.0}};
}

}  // namespace scanforge::color_detail
