#pragma once
// Parsing helpers and the closing summary shared by the subcommands.
#include <CLI/CLI.hpp>
#include <optional>
#include <string>

#include "scanforge/geometry.hpp"
#include "scanforge/pipeline.hpp"

namespace scanforge::cli {

/// "xmin,ymin,zmin,xmax,ymax,zmax" in metres.
Box3d parse_box(const std::string& text);
/// "8G", "512M", "1.5GB", or plain bytes.
std::size_t parse_bytes(const std::string& text);
/// "low,medium,high" observation weights.
void parse_weights(const std::string& text, IntegrationParams& p);

/// Options shared by every command that extracts a mesh.
struct ExtractCliOptions {
  float min_weight = 1.0f;
  bool keep_all = false;
  bool evidence_colors = false;
  double min_component = 0.05;
  std::string device = "auto";
  int threads = 0;
  void add_to(CLI::App* sub);
  void apply(ExtractParams& p) const;
};

std::string human_bytes(double bytes);
/// The closing summary of reconstruct / scan, to stdout.
void print_summary(const ReconstructReport& r);

}  // namespace scanforge::cli

namespace scanforge::cli {
/// Fails early (before any work) when `path` could not be written: its folder is missing or
/// a folder of that name exists. Empty paths are accepted.
void check_output_target(const std::string& path, const char* option);
}  // namespace scanforge::cli
