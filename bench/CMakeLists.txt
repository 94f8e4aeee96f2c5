# Benchmarks. Timings live here and in BENCHMARKS.md, never in pass/fail tests.
# In-process CPU extraction timer (bench/cpu/run.sh runs it; see the file).
add_executable(extract_micro cpu/extract_micro.cpp)
target_include_directories(extract_micro PRIVATE ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(extract_micro PRIVATE scanforge_lib)
set_target_properties(extract_micro PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
if(SCANFORGE_HAVE_CUDA AND TARGET sf_cuda)
  add_executable(gpu_bench gpu_bench.cu)
  set_target_properties(gpu_bench PROPERTIES CUDA_STANDARD 17 CUDA_RUNTIME_LIBRARY Static)
  target_include_directories(gpu_bench PRIVATE ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
  target_compile_options(gpu_bench PRIVATE --expt-relaxed-constexpr --fmad=false -lineinfo)
  target_link_libraries(gpu_bench PRIVATE scanforge_lib sf_cuda)
endif()
