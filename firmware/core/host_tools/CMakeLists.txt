# ss_infer: the firmware's inference on raw CSV vectors (build/host/ss_infer), the firmware
# backend of `slipsense estimate` and the bit-exact tests' reference. Linked against the
# instrumented copy of the core (which includes models/model_default.c), so the bit-exact runs
# also run under ASan + UBSan when SLIPSENSE_SANITIZE is on.
add_executable(ss_infer ss_infer.c)
target_link_libraries(ss_infer PRIVATE ss_core_test)
target_compile_options(ss_infer PRIVATE ${SS_WARNINGS})
ss_sanitize(ss_infer)
set_target_properties(ss_infer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
