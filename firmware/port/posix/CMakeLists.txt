# The SIL node: the firmware core + application + linked model as a host process on a CAN bus.
# Built into the build root (build/host/slipsense_node), where the Python tools look for it.
# Needs the application's port interface (ss_app.h); skipped while the core has none.
if(NOT EXISTS ${PROJECT_SOURCE_DIR}/core/include/ss_app.h)
  message(STATUS "port/posix: core/include/ss_app.h missing, SIL node not built")
  return()
endif()

add_library(ss_posix_bus STATIC bus.c bus_socketcan.c bus_udp_multicast.c can_msgpack.c udp_echo.c)
target_include_directories(ss_posix_bus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ss_posix_bus PUBLIC ss_core)
target_compile_options(ss_posix_bus PRIVATE ${SS_WARNINGS})

add_executable(slipsense_node node_main.c)
target_link_libraries(slipsense_node PRIVATE ss_posix_bus ss_linked_model_h ${SS_LINKED_MODEL_LIB}
  ss_core m)
target_compile_options(slipsense_node PRIVATE ${SS_WARNINGS})
set_target_properties(slipsense_node PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# Unit test of the wire-format codec (the decoder reads untrusted datagrams), under ASan/UBSan.
find_package(PkgConfig QUIET)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(SS_POSIX_CMOCKA QUIET cmocka)
endif()
if(SS_POSIX_CMOCKA_FOUND)
  add_executable(test_can_msgpack tests/test_can_msgpack.c can_msgpack.c)
  target_include_directories(test_can_msgpack PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
    ${SS_POSIX_CMOCKA_INCLUDE_DIRS})
  target_link_libraries(test_can_msgpack PRIVATE ss_core_test ${SS_POSIX_CMOCKA_LIBRARIES})
  target_compile_options(test_can_msgpack PRIVATE ${SS_WARNINGS})
  ss_sanitize(test_can_msgpack)
  add_test(NAME posix_can_msgpack COMMAND test_can_msgpack)

  # The udp_multicast echo filter (port and address).
  add_executable(test_udp_echo tests/test_udp_echo.c udp_echo.c)
  target_include_directories(test_udp_echo PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
    ${SS_POSIX_CMOCKA_INCLUDE_DIRS})
  target_link_libraries(test_udp_echo PRIVATE ${SS_POSIX_CMOCKA_LIBRARIES})
  target_compile_options(test_udp_echo PRIVATE ${SS_WARNINGS})
  ss_sanitize(test_udp_echo)
  add_test(NAME posix_udp_echo COMMAND test_udp_echo)
endif()
