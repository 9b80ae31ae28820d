# ss_infer: the firmware's inference on raw CSV vectors (build/host/ss_infer), the firmware
# backend of `slipsense estimate` and the bit-exact tests' reference.
add_executable(ss_infer ss_infer.c)
target_link_libraries(ss_infer PRIVATE ss_model_default ss_core)
target_compile_options(ss_infer PRIVATE ${SS_WARNINGS})
set_target_properties(ss_infer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
