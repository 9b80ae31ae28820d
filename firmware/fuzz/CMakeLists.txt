# libFuzzer harnesses of the firmware's entry points that take outside data (docs/reliability.md).
# A project of its own, built with clang:
#   cmake -S firmware/fuzz -B build/fuzz -DCMAKE_C_COMPILER=clang && cmake --build build/fuzz
# Every harness links its own instrumented copy of the core, the codec and the model.
cmake_minimum_required(VERSION 3.20)
project(slipsense_fuzz C)

if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz harnesses need clang (libFuzzer): -DCMAKE_C_COMPILER=clang")
endif()

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

get_filename_component(FW ${CMAKE_CURRENT_SOURCE_DIR}/.. ABSOLUTE)
set(FUZZ_FLAGS -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
    -fno-omit-frame-pointer)
set(FUZZ_WARNINGS -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow)

file(GLOB FUZZ_CORE_SOURCES CONFIGURE_DEPENDS ${FW}/core/src/*.c)
list(REMOVE_ITEM FUZZ_CORE_SOURCES ${FW}/core/src/ss_mlp.c)
set(FUZZ_INCLUDES ${CMAKE_CURRENT_SOURCE_DIR} ${FW}/core/include ${FW}/gen ${FW}/models
    ${FW}/port/posix)

# The core and the codec, instrumented like the harnesses.
add_library(ss_fuzz_core STATIC ${FUZZ_CORE_SOURCES} ${FW}/gen/slipsense.c)
target_include_directories(ss_fuzz_core PUBLIC ${FUZZ_INCLUDES})
target_compile_options(ss_fuzz_core PRIVATE ${FUZZ_FLAGS})

# The network engine and the committed models: sanitized and edge-covered, but without compare
# tracing: the hot loops compare on every multiply-accumulate, and tracing those cost more than
# half the run time of every harness for no coverage.
add_library(ss_fuzz_mlp STATIC ${FW}/core/src/ss_mlp.c ${FW}/models/model_default.c
  ${FW}/models/model_four_input.c)
target_include_directories(ss_fuzz_mlp PUBLIC ${FUZZ_INCLUDES})
target_compile_options(ss_fuzz_mlp PRIVATE ${FUZZ_FLAGS} -fno-sanitize-coverage=trace-cmp)

# ss_fuzz(name sources...): build/fuzz/fuzz_<name>.
function(ss_fuzz name)
  add_executable(fuzz_${name} ${ARGN})
  target_link_libraries(fuzz_${name} PRIVATE ss_fuzz_core ss_fuzz_mlp)
  target_compile_options(fuzz_${name} PRIVATE ${FUZZ_FLAGS} ${FUZZ_WARNINGS})
  target_link_options(fuzz_${name} PRIVATE ${FUZZ_FLAGS})
endfunction()

ss_fuzz(can_rx fuzz_can_rx.c fuzz_node.c)
ss_fuzz(contact fuzz_contact.c fuzz_node.c)
ss_fuzz(mlp fuzz_mlp.c)
ss_fuzz(msgpack fuzz_msgpack.c ${FW}/port/posix/can_msgpack.c)
ss_fuzz(selfcal fuzz_selfcal.c)
