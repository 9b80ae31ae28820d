# slipsense firmware: the hardware-independent core, the model, and (per build) the STM32F405 port
# (cross build) or the host tests and the POSIX SIL node (host build).
cmake_minimum_required(VERSION 3.20)
project(slipsense_firmware C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Warnings for every target of the project (host and target builds alike).
set(SS_WARNINGS -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow -Wpedantic)

# The firmware version (NODE_IDENTITY.FwMajor/FwMinor/FwPatch) is the package's: the version line
# of pyproject.toml, for every target here (ss_core, ss_core_test, the ports); a change there
# reconfigures.
set(SS_PYPROJECT ${CMAKE_CURRENT_SOURCE_DIR}/../pyproject.toml)
file(READ ${SS_PYPROJECT} SS_PYPROJECT_TEXT)
string(REGEX MATCH "(^|\n)version = \"([0-9]+)\\.([0-9]+)\\.([0-9]+)\"" SS_FW_VERSION_LINE
  "${SS_PYPROJECT_TEXT}")
if(NOT SS_FW_VERSION_LINE)
  message(FATAL_ERROR "no version = \"X.Y.Z\" line in ${SS_PYPROJECT}")
endif()
add_compile_definitions(SS_FW_VERSION_MAJOR=${CMAKE_MATCH_2} SS_FW_VERSION_MINOR=${CMAKE_MATCH_3}
  SS_FW_VERSION_PATCH=${CMAKE_MATCH_4})
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${SS_PYPROJECT})

# Sanitizers only on host test targets: option is meaningless (and ignored) when cross compiling.
if(NOT CMAKE_CROSSCOMPILING)
  option(SLIPSENSE_SANITIZE "Build host tests and tools with ASan + UBSan" OFF)
  set(SS_SANITIZE_FLAGS "")
  if(SLIPSENSE_SANITIZE)
    set(SS_SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all
        -fno-omit-frame-pointer)
  endif()
endif()

# Apply the sanitizer flags to a host target (tests, host tools); a no-op when they are off.
function(ss_sanitize target)
  if(NOT CMAKE_CROSSCOMPILING AND SS_SANITIZE_FLAGS)
    target_compile_options(${target} PRIVATE ${SS_SANITIZE_FLAGS})
    target_link_options(${target} PRIVATE ${SS_SANITIZE_FLAGS})
  endif()
endfunction()

# The core: contact timing, fixed-point MLP, CRC-8, the application, and the CAN codec generated
# from host/protocol/slipsense.dbc (committed in gen/; tests/protocol/test_codec_current.py keeps it current).
file(GLOB SS_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/src/*.c)
add_library(ss_core STATIC ${SS_CORE_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/gen/slipsense.c)
target_include_directories(ss_core PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/core/include
  ${CMAKE_CURRENT_SOURCE_DIR}/gen)
target_compile_options(ss_core PRIVATE ${SS_WARNINGS})

# The MLP is the hot path: -O2 there even in a size-optimised (MinSizeRel) target build, which
# keeps the SMLAD loop unrolled and requantize inlined (about 600 bytes more than -Os).
if(CMAKE_CROSSCOMPILING)
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/core/src/ss_mlp.c
    PROPERTIES COMPILE_OPTIONS -O2)
endif()
# The plain C kernel everywhere (the benchmark's baseline): -DSLIPSENSE_MLP_PORTABLE=ON.
option(SLIPSENSE_MLP_PORTABLE "Use the portable C dense kernel even where the M4 DSP one exists" OFF)
if(SLIPSENSE_MLP_PORTABLE)
  target_compile_definitions(ss_core PUBLIC SS_MLP_PORTABLE=1)
endif()

# The committed default network (models/model_default.c): what the tests, the golden runners
# and the benchmarks check.
add_library(ss_model_default STATIC ${CMAKE_CURRENT_SOURCE_DIR}/models/model_default.c)
target_include_directories(ss_model_default PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/models)
target_link_libraries(ss_model_default PUBLIC ss_core)
target_compile_options(ss_model_default PRIVATE ${SS_WARNINGS})

# The network the node, ss_infer and the flash image run: the committed default, or the one
# exported into SLIPSENSE_MODEL_DIR (`make firmware MODEL=DIR`; the folder holds one
# model_NAME.c/.h, `slipsense build-model --out DIR` writes them). ss_linked_model.h names it.
set(SLIPSENSE_MODEL_DIR "" CACHE PATH "folder of the exported model to link (empty: models/model_default)")
if(SLIPSENSE_MODEL_DIR)
  file(GLOB SS_LINKED_SOURCES "${SLIPSENSE_MODEL_DIR}/model_*.c")
  list(LENGTH SS_LINKED_SOURCES ss_n_models)
  if(NOT ss_n_models EQUAL 1)
    message(FATAL_ERROR "SLIPSENSE_MODEL_DIR=${SLIPSENSE_MODEL_DIR} holds ${ss_n_models} "
      "model_NAME.c files, not one: give the folder `slipsense build-model --out DIR` wrote")
  endif()
  get_filename_component(ss_stem ${SS_LINKED_SOURCES} NAME_WE)
  string(REGEX REPLACE "^model_" "" SS_LINKED_NAME ${ss_stem})
  if(SS_LINKED_NAME STREQUAL "default")
    message(FATAL_ERROR "${SS_LINKED_SOURCES}: 'default' is the committed model's name; "
      "export the model with another --name")
  endif()
  add_library(ss_linked_model STATIC ${SS_LINKED_SOURCES})
  target_include_directories(ss_linked_model PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/core/include
    ${CMAKE_CURRENT_SOURCE_DIR}/gen)
  target_compile_options(ss_linked_model PRIVATE ${SS_WARNINGS})
  set(SS_LINKED_MODEL_LIB ss_linked_model)  # the node, the image and ss_infer link it
  set(SS_LINKED_HEADER_DIR ${SLIPSENSE_MODEL_DIR})
else()
  set(SS_LINKED_NAME default)
  set(SS_LINKED_MODEL_LIB ss_model_default)  # ss_core_test (ss_infer) holds it already
  set(SS_LINKED_HEADER_DIR ${CMAKE_CURRENT_SOURCE_DIR}/models)
endif()
set(SS_LINKED_HEADER ${SS_LINKED_HEADER_DIR}/model_${SS_LINKED_NAME}.h)
string(TOUPPER ${SS_LINKED_NAME} SS_LINKED_UP)
configure_file(cmake/ss_linked_model.h.in ${CMAKE_BINARY_DIR}/linked/ss_linked_model.h @ONLY)
# ss_linked_model.h and the model header it includes
add_library(ss_linked_model_h INTERFACE)
target_include_directories(ss_linked_model_h INTERFACE ${CMAKE_BINARY_DIR}/linked
  ${SS_LINKED_HEADER_DIR})
# For the size report: "model 0xID, robot 0xHASH (L = ..., ...)", read from the model header.
file(STRINGS ${SS_LINKED_HEADER} ss_id_line REGEX "_ID 0x[0-9A-F]+u")
file(STRINGS ${SS_LINKED_HEADER} ss_robot_line REGEX "_ROBOT_HASH 0x")
string(REGEX MATCH "0x[0-9A-F]+" ss_model_id "${ss_id_line}")
string(REGEX REPLACE ".*_ROBOT_HASH (0x[0-9A-F]+)u /\\* [^:]*: (.*) \\*/.*" "\\1 (\\2)" ss_robot "${ss_robot_line}")
set(SS_LINKED_DESCRIPTION "model ${SS_LINKED_NAME} ${ss_model_id}, robot ${ss_robot}")
message(STATUS "linked ${SS_LINKED_DESCRIPTION}")

if(CMAKE_CROSSCOMPILING)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/port/stm32f4/CMakeLists.txt)
    add_subdirectory(port/stm32f4)
  endif()
  # build/firmware/ss_kernel_selftest.elf: SMLAD vs portable kernel on the target (QEMU).
  if(TARGET ss_port_rt AND COMMAND ss_image)
    add_executable(ss_kernel_selftest tests/arm_kernel_selftest.c)
    target_link_libraries(ss_kernel_selftest PRIVATE ss_port_rt ss_core ss_port_link)
    target_include_directories(ss_kernel_selftest PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/port/stm32f4)
    target_compile_options(ss_kernel_selftest PRIVATE ${SS_WARNINGS})
    ss_image(ss_kernel_selftest)
  endif()
else()
  # Host-side instrumented copies of the core for the tests: ss_core itself stays uninstrumented
  # so the POSIX node and host tools link the same code as the target.
  add_library(ss_core_test STATIC ${SS_CORE_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/gen/slipsense.c
    ${CMAKE_CURRENT_SOURCE_DIR}/models/model_default.c)
  target_include_directories(ss_core_test PUBLIC
    ${CMAKE_CURRENT_SOURCE_DIR}/core/include
    ${CMAKE_CURRENT_SOURCE_DIR}/gen
    ${CMAKE_CURRENT_SOURCE_DIR}/models)
  target_compile_options(ss_core_test PRIVATE ${SS_WARNINGS})
  ss_sanitize(ss_core_test)

  enable_testing()
  add_subdirectory(tests)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/port/posix/CMakeLists.txt)
    add_subdirectory(port/posix)
  endif()
endif()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tools/CMakeLists.txt)
  add_subdirectory(tools)
endif()
