#pragma once
#include <memory>

#include "scanforge/integrate.hpp"

namespace scanforge {
/// CPU backend of Integrator (all cores, oneTBB). Created only through make_integrator().
std::unique_ptr<Integrator> make_cpu_integrator(const VolumeGeometry& geometry,
                                                const IntegrationParams& params);
}  // namespace scanforge
