# deformray-bench: prints build, refit and trace figures; run it through tools/bench.
# `deformray-bench embree` compares against Embree 3; Embree is linked here only, never by src/.
find_package(embree 3 CONFIG QUIET)
if(NOT embree_FOUND)
  message(FATAL_ERROR "Embree 3 not found (the benchmark's Embree comparison needs it): "
                      "install the Debian package libembree-dev (tools/setup.sh does)")
endif()
add_executable(deformray-bench bench.cpp blur_bench.cpp embree_bench.cpp memory.cpp workload.cpp)
target_compile_options(deformray-bench PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray-bench PRIVATE deformray_core CLI11::CLI11 embree)
