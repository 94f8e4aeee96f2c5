# libFuzzer targets, one per parser (scripts/fuzz.sh builds and runs them).
#
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DSCANFORGE_FUZZ=ON \
#     -DSCANFORGE_SANITIZE=address,undefined -DSCANFORGE_CUDA=OFF -DSCANFORGE_TESTS=OFF -DSCANFORGE_BENCH=OFF
#
# Each target links the project's static libraries built with the same sanitizers; those
# libraries are also compiled with -fsanitize=fuzzer-no-link so that libFuzzer sees coverage of
# the parsers themselves, not only of the small target files.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SCANFORGE_FUZZ needs clang (libFuzzer): configure with CC=clang CXX=clang++")
endif()
if(NOT SCANFORGE_SANITIZE MATCHES "address")
  message(FATAL_ERROR "SCANFORGE_FUZZ needs -DSCANFORGE_SANITIZE=address,undefined (the libraries must be "
                      "built with the sanitizers the fuzz targets use)")
endif()

set(SCANFORGE_FUZZ_LIBS sf_io sf_image sf_mesh sf_capture sf_volume)
foreach(lib ${SCANFORGE_FUZZ_LIBS})
  target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link)
endforeach()

# scanforge_fuzz_target(NAME SOURCE [DEFINES ...]) -> build-fuzz/fuzz_NAME
function(scanforge_fuzz_target name source)
  cmake_parse_arguments(F "" "" "DEFINES" ${ARGN})
  add_executable(fuzz_${name} ${CMAKE_CURRENT_SOURCE_DIR}/targets/${source})
  target_include_directories(fuzz_${name} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer -g)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(fuzz_${name} PRIVATE ${F_DEFINES})
  target_link_libraries(fuzz_${name} PRIVATE ${SCANFORGE_FUZZ_LIBS} ${SCANFORGE_PRIVATE_DEPS})
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  list(APPEND SCANFORGE_FUZZ_TARGETS fuzz_${name})
  set(SCANFORGE_FUZZ_TARGETS ${SCANFORGE_FUZZ_TARGETS} PARENT_SCOPE)
endfunction()

scanforge_fuzz_target(png_depth png_depth.cpp)
scanforge_fuzz_target(png_confidence png_confidence.cpp)
scanforge_fuzz_target(exr_depth exr_depth.cpp)
scanforge_fuzz_target(color_image color_image.cpp)
scanforge_fuzz_target(stray_odometry stray_odometry.cpp)
scanforge_fuzz_target(stray_camera_matrix stray_camera_matrix.cpp)
scanforge_fuzz_target(record3d_metadata record3d_metadata.cpp)
scanforge_fuzz_target(seven_scenes_pose seven_scenes_pose.cpp)
scanforge_fuzz_target(seven_scenes_intrinsics seven_scenes_intrinsics.cpp)
scanforge_fuzz_target(redwood_log redwood_log.cpp)
scanforge_fuzz_target(redwood_intrinsics redwood_intrinsics.cpp)
scanforge_fuzz_target(polycam_camera camera_files.cpp DEFINES SF_FUZZ_CAMERA_FILE=0)
scanforge_fuzz_target(scanner3d_frame camera_files.cpp DEFINES SF_FUZZ_CAMERA_FILE=1)
scanforge_fuzz_target(jpeg_size camera_files.cpp DEFINES SF_FUZZ_CAMERA_FILE=2)
scanforge_fuzz_target(arkitscenes_pincam camera_files.cpp DEFINES SF_FUZZ_CAMERA_FILE=3)
scanforge_fuzz_target(arkitscenes_traj camera_files.cpp DEFINES SF_FUZZ_CAMERA_FILE=4)
scanforge_fuzz_target(mesh_stl mesh.cpp DEFINES SF_FUZZ_MESH_FORMAT=0)
scanforge_fuzz_target(mesh_obj mesh.cpp DEFINES SF_FUZZ_MESH_FORMAT=1)
scanforge_fuzz_target(mesh_ply mesh.cpp DEFINES SF_FUZZ_MESH_FORMAT=2)
scanforge_fuzz_target(mesh_off mesh.cpp DEFINES SF_FUZZ_MESH_FORMAT=3)
scanforge_fuzz_target(volume_npy volume_npy.cpp)

# Writes small valid seed files (fuzz/corpus/<target>/) with the project's own encoders.
add_executable(fuzz_make_seeds ${CMAKE_CURRENT_SOURCE_DIR}/make_seeds.cpp)
target_include_directories(fuzz_make_seeds PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(fuzz_make_seeds PRIVATE ${SCANFORGE_FUZZ_LIBS} ${SCANFORGE_PRIVATE_DEPS})
set_target_properties(fuzz_make_seeds PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

add_custom_target(fuzz_all DEPENDS ${SCANFORGE_FUZZ_TARGETS} fuzz_make_seeds)
