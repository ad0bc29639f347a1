# The C++ example controller as a shared library (examples/cpp_controller/pd_controller.cpp),
# linked against the MuJoCo library of the mujoco Python package dualarm runs on (its 3-D
# controller uses MuJoCo's C API as the arms' model library):
#   cmake -S examples/cpp_controller -B build && cmake --build build
#   dualarm validate --scenario models/paper_rac.json --controller build/libpd_controller_cpp.so
# MUJOCO_DIR (the mujoco package's folder) is found from Python3_EXECUTABLE when not given.
cmake_minimum_required(VERSION 3.16)
project(dualarm_pd_controller_cpp LANGUAGES CXX)

if(NOT MUJOCO_DIR)
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  execute_process(
    COMMAND ${Python3_EXECUTABLE} -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))"
    OUTPUT_VARIABLE MUJOCO_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE found)
  if(NOT found EQUAL 0)
    message(FATAL_ERROR "${Python3_EXECUTABLE} cannot import mujoco: give -DMUJOCO_DIR=<the mujoco package's folder>")
  endif()
endif()
file(GLOB MUJOCO_LIBRARY "${MUJOCO_DIR}/libmujoco.so*" "${MUJOCO_DIR}/libmujoco*.dylib")
if(NOT MUJOCO_LIBRARY OR NOT EXISTS "${MUJOCO_DIR}/include/mujoco/mujoco.h")
  message(FATAL_ERROR "${MUJOCO_DIR}: no MuJoCo library and headers there")
endif()
list(GET MUJOCO_LIBRARY 0 MUJOCO_LIBRARY)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_library(pd_controller_cpp SHARED pd_controller.cpp)
target_include_directories(pd_controller_cpp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../../include
                                                     ${MUJOCO_DIR}/include)
target_link_libraries(pd_controller_cpp PRIVATE ${MUJOCO_LIBRARY})
target_compile_features(pd_controller_cpp PRIVATE cxx_std_17)
set_target_properties(pd_controller_cpp PROPERTIES CXX_EXTENSIONS OFF CXX_VISIBILITY_PRESET hidden
                                                   BUILD_RPATH "${MUJOCO_DIR}")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(pd_controller_cpp PRIVATE -Wall -Wextra -Wpedantic)
endif()
