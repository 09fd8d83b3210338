cmake_minimum_required(VERSION 3.20)
project(deformray LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Every dependency is a Debian package; tools/setup.sh installs them all.
macro(require_package name debian)
  find_package(${name} ${ARGN} QUIET)
  if(NOT ${name}_FOUND)
    message(FATAL_ERROR "${name} not found: install the Debian package ${debian} (tools/setup.sh does)")
  endif()
endmacro()
require_package(glm libglm-dev CONFIG)
require_package(OpenMesh libopenmesh-dev CONFIG)
require_package(TBB libtbb-dev CONFIG)
require_package(CLI11 libcli11-dev CONFIG)
# zlib's CRC-32 checks every chunk of a PNG frame before libpng decodes it (io/image_io.cpp).
require_package(ZLIB zlib1g-dev)
find_package(PkgConfig QUIET)
if(NOT PkgConfig_FOUND)
  message(FATAL_ERROR "pkg-config not found: install the Debian package pkg-config")
endif()
# OpenImageIO's own CMake config in Debian 12 requires OpenCV headers; its pkg-config works. Only
# the image module links it (below).
pkg_check_modules(OIIO QUIET IMPORTED_TARGET OpenImageIO)
if(NOT OIIO_FOUND)
  message(FATAL_ERROR "OpenImageIO not found: install the Debian package libopenimageio-dev")
endif()
pkg_check_modules(TOMLPP QUIET IMPORTED_TARGET tomlplusplus)
if(NOT TOMLPP_FOUND)
  message(FATAL_ERROR "toml++ not found: install the Debian package libtomlplusplus-dev")
endif()
pkg_check_modules(ASSIMP QUIET IMPORTED_TARGET assimp)
if(NOT ASSIMP_FOUND)
  message(FATAL_ERROR "Assimp not found: install the Debian package libassimp-dev")
endif()

set(DR_WARNINGS -Wall -Wextra)
# Traversal must round every product and sum on its own, as the scalar tests do (trace/kernels.h):
# clang fuses by default wherever a target has FMA, GCC only outside ISO mode.
add_compile_options(-ffp-contract=off)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 reports -Wrestrict inside libstdc++ for `"literal" + std::string` at -O2 and above, a
  # known false positive (GCC bug 105329) that names no line of ours.
  list(APPEND DR_WARNINGS -Wno-restrict)
endif()

# Checked builds, for every target: tools/ci-sanitizers.sh (address,undefined and thread) and
# tools/ci-fuzz.sh (DEFORMRAY_FUZZ with clang: coverage for libFuzzer in every library).
set(DEFORMRAY_SANITIZE "" CACHE STRING "sanitizers for every target, e.g. address,undefined")
option(DEFORMRAY_FUZZ "also build the libFuzzer targets under tests/fuzz (clang only)" OFF)
if(DEFORMRAY_SANITIZE)
  add_compile_options(-fsanitize=${DEFORMRAY_SANITIZE} -fno-sanitize-recover=all
    -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${DEFORMRAY_SANITIZE})
endif()
if(DEFORMRAY_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DEFORMRAY_FUZZ needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

# Geometry alone: what both the deformers and the tree know.
add_library(deformray_geom src/geom/mesh.cpp)
target_include_directories(deformray_geom PUBLIC src)
target_compile_options(deformray_geom PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray_geom PUBLIC glm::glm)

# What rays walk (src/trace): the kernels are compiled once per instruction set, each translation
# unit with its own flags, and reached through one table (trace/kernels.h). -ffp-contract=off
# (above) keeps every product and sum apart where the set has fused multiply-adds (AVX-512F
# does): a fused one would round once where the scalar tests round twice. (-mno-fma would not
# do: clang then drops AVX-512F too.)
add_library(deformray_trace
  src/trace/kernels_sse2.cpp
  src/trace/kernels_avx2.cpp
  src/trace/kernels_avx512.cpp
  src/trace/mesh_trace_tree.cpp
  src/trace/simd_isa.cpp
  src/trace/wide_bvh.cpp
)
set(DR_AVX2_FLAGS -mavx2 -mpopcnt)
set(DR_AVX512_FLAGS -mavx512f -mavx512vl -mavx512dq -mavx512bw -mavx2 -mpopcnt)
set_source_files_properties(src/trace/kernels_avx2.cpp PROPERTIES COMPILE_OPTIONS
  "${DR_AVX2_FLAGS}")
set_source_files_properties(src/trace/kernels_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "${DR_AVX512_FLAGS}")
target_include_directories(deformray_trace PUBLIC src)
target_compile_options(deformray_trace PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray_trace PUBLIC deformray_geom TBB::tbb)

add_library(deformray_core
  src/bvh/build.cpp
  src/bvh/build_lbvh.cpp
  src/bvh/build_temporal.cpp
  src/bvh/metrics.cpp
  src/bvh/mesh_bvh.cpp
  src/bvh/rotate.cpp
  src/bvh/subtree_rebuild.cpp
  src/trace/motion_trace_tree.cpp
  src/io/mesh_io.cpp
  src/io/rays_file.cpp
  src/io/sequence.cpp
  src/io/sequence_motion.cpp
  src/io/file_checks.cpp
  src/io/mesh_text.cpp
  src/io/mesh_binary.cpp
  src/io/deform_spec.cpp
  src/io/image_io.cpp
  src/io/frame_pattern.cpp
  src/io/stats.cpp
  src/io/anim_import.cpp
  src/io/assimp_import.cpp
  src/io/gltf_samplers.cpp
  src/io/json.cpp
  src/io/keyframe_header.cpp
  src/io/md3_reader.cpp
  src/io/vertex_weld.cpp
  src/io/movie.cpp
  src/io/aff_reader.cpp
  src/io/aff_scene.cpp
  src/policy/maintained_tree.cpp
  src/policy/policy.cpp
  src/scene/scene.cpp
  src/scene/frame_update.cpp
  src/scene/frames_ahead.cpp
  src/scene/trace.cpp
  src/render/render.cpp
)
target_include_directories(deformray_core PUBLIC src)
target_compile_options(deformray_core PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray_core PUBLIC deformray_anim deformray_geom deformray_trace TBB::tbb OpenMeshCore
  PkgConfig::TOMLPP PkgConfig::ASSIMP ZLIB::ZLIB)

# Deformers know geometry only (glm), not trees or scenes.
add_library(deformray_anim
  anim/deformer.cpp
  anim/procedural.cpp
  anim/skinning.cpp
  anim/keyframes.cpp
  anim/tpa_deformer.cpp
  anim/curve.cpp
  anim/motion.cpp
  anim/morph.cpp
)
target_include_directories(deformray_anim PUBLIC .)
target_compile_options(deformray_anim PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray_anim PUBLIC deformray_geom TBB::tbb)

# The frame loop and interrupt handling shared by `render` and `sweep`, in a library of their own
# so the soak test drives the very loop the CLI runs.
add_library(deformray_loop
  src/app/frame_loop.cpp
  src/app/interrupt.cpp
)
target_compile_options(deformray_loop PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray_loop PUBLIC deformray_core)

add_executable(deformray
  src/app/main.cpp
  src/app/cli_flags.cpp
  src/app/cmd_raycast.cpp
  src/app/cmd_rays.cpp
  src/app/cmd_info.cpp
  src/app/cmd_render.cpp
  src/app/cmd_sweep.cpp
  src/app/cmd_bake.cpp
  src/app/cmd_plan.cpp
  src/app/cmd_verify.cpp
  src/app/cmd_movie.cpp
)
target_compile_options(deformray PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray PRIVATE deformray_loop CLI11::CLI11)

# Image I/O (io/image_module.h): only the image module links OpenImageIO, whose Debian package
# maps a great many shared libraries into a process at start-up. By default the module is a
# shared object of its own, deformray_image_io.so beside the binary (../lib/deformray/ once
# installed), loaded by io/image_module_load.cpp the first time an image is read or written, so
# commands that touch no image start without it. DEFORMRAY_LINK_IMAGE_IO links it in instead (a static or
# single-file build).
option(DEFORMRAY_LINK_IMAGE_IO "link image I/O (OpenImageIO) in, not load it when needed" OFF)
target_sources(deformray_core PRIVATE src/io/image_module_load.cpp)
if(DEFORMRAY_LINK_IMAGE_IO)
  target_sources(deformray_core PRIVATE src/io/image_module.cpp)
  target_compile_definitions(deformray_core PUBLIC DEFORMRAY_LINK_IMAGE_IO)
  target_link_libraries(deformray_core PUBLIC PkgConfig::OIIO)
else()
  add_library(deformray_image_io MODULE src/io/image_module.cpp)
  set_target_properties(deformray_image_io PROPERTIES PREFIX "" CXX_VISIBILITY_PRESET hidden
    VISIBILITY_INLINES_HIDDEN ON LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_include_directories(deformray_image_io PRIVATE src)
  target_compile_options(deformray_image_io PRIVATE ${DR_WARNINGS})
  target_link_libraries(deformray_image_io PRIVATE PkgConfig::OIIO)
  # The module resolves nothing from the binary that loads it. (Sanitized builds leave the
  # sanitizer runtime's symbols to the binary, as clang links it into executables only.)
  if(NOT DEFORMRAY_SANITIZE AND NOT DEFORMRAY_FUZZ)
    target_link_options(deformray_image_io PRIVATE -Wl,--no-undefined)
  endif()
  target_link_libraries(deformray_core PUBLIC ${CMAKE_DL_LIBS})
  add_dependencies(deformray deformray_image_io)
  install(TARGETS deformray_image_io LIBRARY DESTINATION lib/deformray)
endif()
install(TARGETS deformray RUNTIME DESTINATION bin)

option(DEFORMRAY_BENCHMARK "build tools/benchmark (links Embree)" ON)
if(DEFORMRAY_BENCHMARK)
  add_subdirectory(tools/benchmark)
endif()
include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
  add_subdirectory(tests/fuzz)
endif()
