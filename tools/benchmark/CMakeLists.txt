# deformray-bench: prints build, refit and trace figures; run it through tools/bench.
add_executable(deformray-bench bench.cpp)
target_compile_options(deformray-bench PRIVATE ${DR_WARNINGS})
target_link_libraries(deformray-bench PRIVATE deformray_core CLI11::CLI11)
