# STM32F405 port (cross build only): runtime (startup, faults, semihosting), drivers, and the
# flash image build/firmware/slipsense.{elf,bin,hex,map} with its size report.
set(SS_PORT_DIR ${CMAKE_CURRENT_SOURCE_DIR})

# Objects, not archives: the strong fault handlers must override startup.c's weak aliases.
add_library(ss_port_rt OBJECT startup.c fault.c fault_handlers.c semihost.c text.c)
target_include_directories(ss_port_rt PUBLIC ${SS_PORT_DIR})
target_compile_options(ss_port_rt PRIVATE ${SS_WARNINGS})

add_library(ss_port_drivers OBJECT clock.c tim2.c iwdg.c usart.c bxcan.c)
target_include_directories(ss_port_drivers PUBLIC ${SS_PORT_DIR})
target_link_libraries(ss_port_drivers PUBLIC ss_core)
target_compile_options(ss_port_drivers PRIVATE ${SS_WARNINGS})

# Link settings every STM32F405 image shares.
add_library(ss_port_link INTERFACE)
target_link_options(ss_port_link INTERFACE -T${SS_PORT_DIR}/stm32f405.ld -nostartfiles
  -Wl,--print-memory-usage)
set_property(TARGET ss_port_link PROPERTY INTERFACE_LINK_DEPENDS ${SS_PORT_DIR}/stm32f405.ld)

# Post-build: .bin, .hex and the size report against the budget (fails the build when over).
function(ss_image target)
  set_target_properties(${target} PROPERTIES SUFFIX ".elf"
    RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_link_options(${target} PRIVATE -Wl,-Map=${CMAKE_BINARY_DIR}/${target}.map)
  add_custom_command(TARGET ${target} POST_BUILD
    COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:${target}> ${CMAKE_BINARY_DIR}/${target}.bin
    COMMAND ${CMAKE_OBJCOPY} -O ihex $<TARGET_FILE:${target}> ${CMAKE_BINARY_DIR}/${target}.hex
    COMMAND ${CMAKE_COMMAND} -DELF=$<TARGET_FILE:${target}> -DSIZE=${CMAKE_SIZE} ${ARGN}
            -P ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/size_report.cmake
    VERBATIM)
endfunction()

add_executable(slipsense main.c)
target_link_libraries(slipsense PRIVATE ss_port_rt ss_port_drivers ss_linked_model_h
  ${SS_LINKED_MODEL_LIB} ss_core ss_port_link)
target_compile_options(slipsense PRIVATE ${SS_WARNINGS})
ss_image(slipsense -DFLASH_BUDGET=131072 -DRAM_BUDGET=16384 "-DMODEL=${SS_LINKED_DESCRIPTION}")
# The flash image's report on every build, also when nothing had to be relinked.
add_custom_target(slipsense_size ALL
  COMMAND ${CMAKE_COMMAND} -DELF=$<TARGET_FILE:slipsense> -DSIZE=${CMAKE_SIZE}
          -DFLASH_BUDGET=131072 -DRAM_BUDGET=16384 "-DMODEL=${SS_LINKED_DESCRIPTION}"
          -P ${SS_PORT_DIR}/size_report.cmake
  DEPENDS slipsense VERBATIM)
