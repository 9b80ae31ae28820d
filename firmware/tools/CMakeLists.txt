# Firmware tools: the golden-vector runner (one source, host and ARM), ss_infer (the core's
# inference as a CSV filter), host tests of the STM32 driver logic against fake register blocks,
# and the QEMU instruction-count plugin (host build).
set(SS_PORT_STM32_DIR ${PROJECT_SOURCE_DIR}/port/stm32f4)

if(CMAKE_CROSSCOMPILING)
  if(TARGET ss_port_rt)
    # build/firmware/slipsense_golden.elf: the core as the flash image builds it (DSP kernel).
    add_executable(slipsense_golden golden.c golden_arm.c)
    target_link_libraries(slipsense_golden PRIVATE ss_port_rt ss_core ss_model_default ss_port_link)
    target_compile_options(slipsense_golden PRIVATE ${SS_WARNINGS})
    ss_image(slipsense_golden)

    # Benchmark variants of the golden image from their own copies of the core (the whole copy
    # at one optimisation level; the shipped ss_core builds ss_mlp.c at -O2, the rest -Os): the
    # portable C kernel (SS_MLP_PORTABLE) at -O2 is the baseline, the -Os builds show what the
    # size optimisation would cost.
    function(ss_golden_variant name)
      cmake_parse_arguments(V "" "" "DEFS;OPTS" ${ARGN})
      add_library(ss_core_${name} STATIC ${SS_CORE_SOURCES} ${PROJECT_SOURCE_DIR}/gen/slipsense.c)
      target_include_directories(ss_core_${name} PUBLIC ${PROJECT_SOURCE_DIR}/core/include
        ${PROJECT_SOURCE_DIR}/gen ${PROJECT_SOURCE_DIR}/models)
      target_compile_definitions(ss_core_${name} PUBLIC ${V_DEFS})
      target_compile_options(ss_core_${name} PRIVATE ${SS_WARNINGS} ${V_OPTS})
      add_executable(slipsense_golden_${name} golden.c golden_arm.c
        ${PROJECT_SOURCE_DIR}/models/model_default.c)
      target_link_libraries(slipsense_golden_${name} PRIVATE ss_port_rt ss_core_${name}
        ss_port_link)
      target_compile_options(slipsense_golden_${name} PRIVATE ${SS_WARNINGS})
      ss_image(slipsense_golden_${name})
    endfunction()
    ss_golden_variant(portable_o2 DEFS SS_MLP_PORTABLE OPTS -O2)
    ss_golden_variant(portable_os DEFS SS_MLP_PORTABLE)
    ss_golden_variant(dsp_os)
  endif()
else()
  # build/host/slipsense_golden
  add_executable(slipsense_golden_host golden.c golden_host.c)
  set_target_properties(slipsense_golden_host PROPERTIES OUTPUT_NAME slipsense_golden
    RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_link_libraries(slipsense_golden_host PRIVATE ss_core ss_model_default)
  target_compile_options(slipsense_golden_host PRIVATE ${SS_WARNINGS})

  find_package(PkgConfig QUIET)
  if(PKG_CONFIG_FOUND)
    pkg_check_modules(SS_CMOCKA QUIET cmocka)
  endif()
  if(NOT SS_CMOCKA_FOUND)
    find_library(SS_CMOCKA_LIBRARIES cmocka)
    find_path(SS_CMOCKA_INCLUDE_DIRS cmocka.h)
    if(NOT SS_CMOCKA_LIBRARIES OR NOT SS_CMOCKA_INCLUDE_DIRS)
      message(FATAL_ERROR "cmocka not found: install libcmocka-dev (make setup does)")
    endif()
  endif()
  add_executable(test_stm32_drivers ${SS_PORT_STM32_DIR}/tests/test_drivers.c
    ${SS_PORT_STM32_DIR}/clock.c ${SS_PORT_STM32_DIR}/tim2.c ${SS_PORT_STM32_DIR}/iwdg.c
    ${SS_PORT_STM32_DIR}/usart.c ${SS_PORT_STM32_DIR}/bxcan.c ${SS_PORT_STM32_DIR}/fault.c
    ${SS_PORT_STM32_DIR}/text.c)
  target_include_directories(test_stm32_drivers PRIVATE ${SS_PORT_STM32_DIR}
    ${PROJECT_SOURCE_DIR}/core/include ${PROJECT_SOURCE_DIR}/gen ${SS_CMOCKA_INCLUDE_DIRS})
  target_link_libraries(test_stm32_drivers PRIVATE ${SS_CMOCKA_LIBRARIES})
  target_compile_options(test_stm32_drivers PRIVATE ${SS_WARNINGS})
  ss_sanitize(test_stm32_drivers)
  add_test(NAME test_stm32_drivers COMMAND test_stm32_drivers)
  set_tests_properties(test_stm32_drivers PROPERTIES TIMEOUT 60)

  # ss_infer: the firmware's inference on raw CSV vectors (build/host/ss_infer), the firmware
  # backend of `slipsense estimate` and the bit-exact tests' reference, running the linked
  # model (ss_linked_model.h). Linked against the instrumented copy of the core (which includes
  # models/model_default.c), so the bit-exact runs also run under ASan + UBSan when
  # SLIPSENSE_SANITIZE is on.
  add_executable(ss_infer ss_infer.c)
  target_link_libraries(ss_infer PRIVATE ss_core_test ss_linked_model_h)
  if(SLIPSENSE_MODEL_DIR)
    target_link_libraries(ss_infer PRIVATE ss_linked_model)
  endif()
  target_compile_options(ss_infer PRIVATE ${SS_WARNINGS})
  ss_sanitize(ss_infer)
  set_target_properties(ss_infer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

  add_subdirectory(qemu_plugin ${CMAKE_BINARY_DIR}/qemu)
endif()
