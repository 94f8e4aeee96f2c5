#pragma once
/// \file device.hpp
/// Compute device selection. The one place that resolves a request to a backend is
/// src/backend/dispatch.cpp.
#include <string>

namespace scanforge {

enum class Device { auto_select, cpu, cuda };

/// Parses "auto", "cpu" or "cuda"; throws Error(invalid_input) otherwise.
Device parse_device(const std::string& text);
const char* to_string(Device d);

/// True when this build has the CUDA backend and a usable GPU is present.
bool cuda_available();
/// Resolves auto_select to cpu or cuda; throws Error(device) when cuda is requested but absent.
Device resolve_device(Device requested);

/// True when extraction can run on CUDA (a CUDA build with a usable GPU).
bool cuda_extraction_available();
/// The device an extraction runs on: cuda only when asked for by name (throws Error(device)
/// when absent, as resolve_device does); auto_select extracts on the CPU, because the CUDA
/// extraction, whose policy-filled field and sample gathering still run on the host, measured
/// slower than the CPU path on the same machine (BENCHMARKS.md, GPU).
Device extraction_device(Device requested);

/// Number of CPU worker threads used by CPU kernels (0 = all hardware threads).
void set_cpu_threads(int threads);
int cpu_threads();

}  // namespace scanforge
