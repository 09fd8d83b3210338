require_package(Catch2 catch2 CONFIG)
include(Catch)

add_executable(deformray_tests
  main.cpp
  test_refit.cpp
  test_rotate.cpp
  test_triangle.cpp
  test_traverse.cpp
  test_occluder_cache.cpp
  test_ray_packets.cpp
  test_kernels.cpp
  kernel_probes_sse2.cpp
  kernel_probes_avx2.cpp
  kernel_probes_avx512.cpp
  test_wide.cpp
  test_build.cpp
  test_build_memory.cpp
  test_subtree_rebuild.cpp
  test_mesh_io.cpp
  test_cli.cpp
  test_render.cpp
  test_sequence.cpp
  test_policy.cpp
  test_render_cli.cpp
  test_anim_import.cpp
  test_anim.cpp
  test_anim_sequences.cpp
  test_sweep.cpp
  test_auto_policy.cpp
  test_topology.cpp
  test_farm.cpp
  test_soak.cpp
  test_reliability_cli.cpp
  test_image_io.cpp
  test_vertex_weld.cpp
  test_temporal.cpp
  test_aff.cpp
  test_curves.cpp
  test_scene_motion.cpp
  test_movie.cpp
  test_morph.cpp
  test_node_anim.cpp
  test_motion_blur.cpp
  test_motion_trace.cpp
  test_startup.cpp
)
target_compile_options(deformray_tests PRIVATE ${DR_WARNINGS})
# The kernels' probes are compiled as the kernels are, with each instruction set's flags.
set_source_files_properties(kernel_probes_avx2.cpp PROPERTIES COMPILE_OPTIONS "${DR_AVX2_FLAGS}")
set_source_files_properties(kernel_probes_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "${DR_AVX512_FLAGS}")
# The tests read frames back with OpenImageIO themselves (render_support.h).
target_link_libraries(deformray_tests PRIVATE deformray_loop Catch2::Catch2 PkgConfig::OIIO)
target_compile_definitions(deformray_tests PRIVATE
  DEFORMRAY_BIN="$<TARGET_FILE:deformray>"
  DEFORMRAY_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(deformray_tests deformray)
# The test binary is not beside the image module: test_startup.cpp points the loader at it.
if(TARGET deformray_image_io)
  target_compile_definitions(deformray_tests PRIVATE
    DEFORMRAY_IMAGE_MODULE="$<TARGET_FILE:deformray_image_io>")
endif()
catch_discover_tests(deformray_tests)

# Each kernel translation unit defines one symbol with external linkage, its table: any other
# (an inline function the compiler kept out of line) would be one symbol for every instruction
# set, of whichever one the linker keeps, and could run AVX-512 code on a CPU without it. Checked
# builds inline too little for that to hold (sanitizers keep even glm's one-liners out of line),
# so it is asserted of the optimised builds users run.
if(NOT DEFORMRAY_SANITIZE AND NOT DEFORMRAY_FUZZ)
  add_test(NAME kernels_export_only_their_tables
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_kernel_symbols.sh
            $<TARGET_OBJECTS:deformray_trace> $<TARGET_OBJECTS:deformray_tests>
    COMMAND_EXPAND_LISTS)
endif()

# A real single-node Slurm cluster renders a sequence as a job array (needs root, slurm-wlm and
# munge; tools/setup.sh installs them). Fails, never skips, where Slurm cannot run.
add_test(NAME slurm_job_array
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm/test_slurm_array.sh $<TARGET_FILE:deformray>
          ${PROJECT_SOURCE_DIR})
set_tests_properties(slurm_job_array PROPERTIES TIMEOUT 300)
if(DEFORMRAY_SANITIZE)
  # The kill-mid-frame step needs a frame of seconds: 128 samples at 800x600 took about 160 s
  # under AddressSanitizer (measured), past the timeout; 16 take about 20 s. (Release uses 384.)
  set_tests_properties(slurm_job_array PROPERTIES ENVIRONMENT DEFORMRAY_SLURM_SLOW_SAMPLES=16)
endif()
