cmake_minimum_required(VERSION 3.25)
project(ScanForge VERSION 0.1.0 LANGUAGES CXX)

# ---------------------------------------------------------------------------------------
# Options
set(SCANFORGE_CUDA "AUTO" CACHE STRING "Build the CUDA backend: AUTO, ON or OFF")
set_property(CACHE SCANFORGE_CUDA PROPERTY STRINGS AUTO ON OFF)
option(SCANFORGE_TESTS "Build the tests" ON)
option(SCANFORGE_BENCH "Build the benchmarks" ON)
option(SCANFORGE_FUZZ "Build libFuzzer targets (needs clang)" OFF)
set(SCANFORGE_SANITIZE "" CACHE STRING "Sanitizers for the whole build, e.g. address,undefined or thread")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

if(SCANFORGE_SANITIZE)
  add_compile_options(-fsanitize=${SCANFORGE_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${SCANFORGE_SANITIZE})
endif()

# ---------------------------------------------------------------------------------------
# Dependencies: Debian packages only (scripts/setup.sh installs them).
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenEXR CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(fmt CONFIG REQUIRED)
find_package(TBB CONFIG REQUIRED)
find_package(Threads REQUIRED)
set(SCANFORGE_PRIVATE_DEPS PNG::PNG JPEG::JPEG OpenEXR::OpenEXR nlohmann_json::nlohmann_json fmt::fmt TBB::tbb)

# ---------------------------------------------------------------------------------------
# CUDA backend (optional, detected)
set(SCANFORGE_HAVE_CUDA OFF)
if(NOT SCANFORGE_CUDA STREQUAL "OFF")
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
      set(CMAKE_CUDA_ARCHITECTURES "90-real;90-virtual")
    endif()
    enable_language(CUDA)
    set(SCANFORGE_HAVE_CUDA ON)
  elseif(SCANFORGE_CUDA STREQUAL "ON")
    message(FATAL_ERROR "SCANFORGE_CUDA=ON but no CUDA compiler was found")
  endif()
endif()
message(STATUS "ScanForge CUDA backend: ${SCANFORGE_HAVE_CUDA}")

# ---------------------------------------------------------------------------------------
# The library: one static library per module folder under src/, in dependency order.
# scanforge_module(NAME [DIRS more folders] [DEPS libs]) builds src/NAME/*.cpp as sf_NAME.
function(scanforge_module name)
  cmake_parse_arguments(M "" "" "DEPS;DIRS" ${ARGN})
  set(srcs)
  foreach(d ${name} ${M_DIRS})
    file(GLOB s CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${d}/*.cpp)
    list(APPEND srcs ${s})
  endforeach()
  if(NOT srcs)  # a module still being written: header-only for now
    add_library(sf_${name} INTERFACE)
    target_include_directories(sf_${name} INTERFACE ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
    target_link_libraries(sf_${name} INTERFACE ${M_DEPS})
    return()
  endif()
  add_library(sf_${name} STATIC ${srcs})
  target_include_directories(sf_${name} PUBLIC ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
  target_compile_options(sf_${name} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  target_link_libraries(sf_${name} PUBLIC ${M_DEPS} Threads::Threads PRIVATE ${SCANFORGE_PRIVATE_DEPS})
  set_target_properties(sf_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON LINKER_LANGUAGE CXX)
endfunction()

scanforge_module(io DIRS util)
scanforge_module(image DEPS sf_io)
scanforge_module(mesh DEPS sf_io)
scanforge_module(capture DEPS sf_image sf_io)
scanforge_module(volume DEPS sf_io)
scanforge_module(extract DEPS sf_volume sf_mesh)
scanforge_module(integrate DEPS sf_volume)
scanforge_module(sim DEPS sf_mesh sf_image sf_io)
scanforge_module(backend DIRS backend/cpu DEPS sf_integrate sf_extract sf_capture)
scanforge_module(color DEPS sf_capture sf_image sf_mesh)
scanforge_module(pipeline DEPS sf_backend sf_capture sf_color sf_sim sf_refine)
# The per-voxel math is shared with the CUDA backend: no contraction into FMA, so that both
# round identically whatever -march a user builds with.
foreach(t sf_integrate sf_extract)
  if(TARGET ${t})
    get_target_property(type ${t} TYPE)
    if(NOT type STREQUAL "INTERFACE_LIBRARY")
      target_compile_options(${t} PRIVATE -ffp-contract=off)
    endif()
  endif()
endforeach()
scanforge_module(session DEPS sf_pipeline)
scanforge_module(compare DEPS sf_mesh sf_sim)
scanforge_module(refine DEPS sf_volume sf_integrate)

if(SCANFORGE_HAVE_CUDA)
  file(GLOB SCANFORGE_CUDA_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/backend/cuda/*.cu)
  if(SCANFORGE_CUDA_SOURCES)
    add_library(sf_cuda STATIC ${SCANFORGE_CUDA_SOURCES})
    set_target_properties(sf_cuda PROPERTIES CUDA_STANDARD 17 POSITION_INDEPENDENT_CODE ON
      CUDA_RUNTIME_LIBRARY Static)
    target_include_directories(sf_cuda PRIVATE ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
    # --fmad=false: the per-voxel math must round exactly as on the CPU (parity tests).
    target_compile_options(sf_cuda PRIVATE --expt-relaxed-constexpr -lineinfo --fmad=false)
    target_link_libraries(sf_cuda PUBLIC sf_volume sf_mesh sf_extract)
    target_compile_definitions(sf_backend PRIVATE SCANFORGE_HAVE_CUDA=1)
    target_link_libraries(sf_backend PUBLIC sf_cuda)
  endif()
endif()

add_library(scanforge_lib INTERFACE)
target_link_libraries(scanforge_lib INTERFACE sf_compare sf_refine sf_session sf_pipeline sf_color sf_backend sf_sim sf_integrate
  sf_extract sf_volume sf_capture sf_mesh sf_image sf_io)

# ---------------------------------------------------------------------------------------
# The CLI: build/scanforge
file(GLOB SCANFORGE_APP_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/apps/*.cpp)
add_executable(scanforge ${SCANFORGE_APP_SOURCES})
target_compile_options(scanforge PRIVATE -Wall -Wextra -Wno-unused-parameter)
target_include_directories(scanforge PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(scanforge PRIVATE scanforge_lib CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)

# ---------------------------------------------------------------------------------------
# Tests: tests/<module>/*.cpp -> test_<module>; tests/common/*.cpp are shared helpers.
if(SCANFORGE_TESTS)
  enable_testing()
  find_package(GTest CONFIG REQUIRED)
  include(GoogleTest)
  # CpuIntegrator.OracleTests.<name>: the integrator's oracle tests (oracle_filter, set below)
  # run with the environment setting `env`.
  function(scanforge_oracle_variant name env)
    add_test(NAME CpuIntegrator.OracleTests.${name} COMMAND test_integrate --gtest_filter=${oracle_filter})
    set_tests_properties(CpuIntegrator.OracleTests.${name} PROPERTIES ENVIRONMENT ${env} LABELS integrate TIMEOUT 600)
  endfunction()
  file(GLOB SCANFORGE_TEST_COMMON CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/common/*.cpp)
  file(GLOB test_dirs LIST_DIRECTORIES true RELATIVE ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR}/tests/*)
  foreach(d ${test_dirs})
    if(IS_DIRECTORY ${PROJECT_SOURCE_DIR}/tests/${d} AND NOT d STREQUAL "common" AND NOT d STREQUAL "data")
      file(GLOB tsrc CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/${d}/*.cpp)
      if(tsrc)
        add_executable(test_${d} ${tsrc} ${SCANFORGE_TEST_COMMON})
        target_include_directories(test_${d} PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/tests)
        target_compile_options(test_${d} PRIVATE -Wall -Wextra -Wno-unused-parameter)
        target_compile_definitions(test_${d} PRIVATE
          SCANFORGE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
          SCANFORGE_SHARED_DATA="${PROJECT_SOURCE_DIR}/../shared/data"
          SCANFORGE_CLI="${CMAKE_BINARY_DIR}/scanforge")
        # A module's tests link that module (and what it depends on); other folders link all.
        if(TARGET sf_${d})
          set(test_lib sf_${d})
        else()
          set(test_lib scanforge_lib)
        endif()
        target_link_libraries(test_${d} PRIVATE ${test_lib} GTest::gtest GTest::gtest_main ${SCANFORGE_PRIVATE_DEPS})
        gtest_discover_tests(test_${d} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1200 LABELS ${d})
        if(d STREQUAL "integrate")
          # The same oracle tests on the scalar path (the CPU integrator's AVX2 lanes turned off)
          # and with each form of pass 2's pixel loads (the CPU picks one: use_soft_gather()).
          set(oracle_filter CpuIntegrator.BlockLoopGivesThePerVoxelFunctionsResult:CpuIntegrator.BlocksAreThoseTheSegmentsSamplesFallIn:CpuIntegrator.CarvingIsTheSeenEmptyRuleFrameAfterFrame)
          scanforge_oracle_variant(Scalar SCANFORGE_NO_AVX2=1)
          scanforge_oracle_variant(SoftGather SCANFORGE_GATHER=soft)
          scanforge_oracle_variant(HardwareGather SCANFORGE_GATHER=hardware)
        endif()
      endif()
    endif()
  endforeach()
endif()

if(SCANFORGE_BENCH AND EXISTS ${PROJECT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
if(SCANFORGE_FUZZ AND EXISTS ${PROJECT_SOURCE_DIR}/fuzz/CMakeLists.txt)
  add_subdirectory(fuzz)
endif()
