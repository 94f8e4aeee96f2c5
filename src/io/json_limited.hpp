#pragma once
// JSON from outside, parsed with the nesting-depth limit (Limits::max_json_depth) that every
// JSON file ScanForge reads obeys: a hostile file can neither exhaust the stack nor be
// half-understood. Deeper nesting throws Error(limit_exceeded) naming the file and the option;
// a syntax error is left to the caller as nlohmann::json::exception, so that each reader words
// it for its own file.
#include <filesystem>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "scanforge/error.hpp"
#include "scanforge/limits.hpp"

namespace scanforge::io {

inline nlohmann::json parse_json_limited(std::string_view text, const std::filesystem::path& path,
                                         const Limits& limits) {
  using E = nlohmann::json::parse_event_t;
  int depth = 0;
  nlohmann::json::parser_callback_t cb = [&](int, E event, nlohmann::json&) {
    if (event == E::object_start || event == E::array_start) {
      if (++depth > limits.max_json_depth)
        throw Error(ErrorKind::limit_exceeded,
                    path.string() + ": JSON nesting deeper than " + std::to_string(limits.max_json_depth) +
                        " levels, over the limit max_json_depth (Limits::max_json_depth; raise it with "
                        "--max-json-depth)");
    } else if (event == E::object_end || event == E::array_end) {
      --depth;
    }
    return true;
  };
  return nlohmann::json::parse(text, cb);
}

}  // namespace scanforge::io
