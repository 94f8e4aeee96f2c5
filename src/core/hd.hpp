#pragma once
// Host/device annotations: the per-voxel math in src/core is compiled both by the C++
// compiler (CPU backend) and by nvcc (CUDA backend) from the same source.
#if defined(__CUDACC__)
#define SF_HD __host__ __device__ __forceinline__
#else
#define SF_HD inline
#endif
