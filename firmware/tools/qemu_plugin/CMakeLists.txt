# QEMU TCG plugin of the project's own (host build only): build/host/qemu/libinsn_count.so.
add_library(insn_count MODULE insn_count.c)
target_include_directories(insn_count PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_options(insn_count PRIVATE -Wall -Wextra -Werror -fvisibility=hidden)
set_target_properties(insn_count PROPERTIES PREFIX "lib" C_VISIBILITY_PRESET hidden)
