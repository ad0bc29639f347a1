# The C++ example controller as a shared library (examples/cpp_controller/pd_controller.cpp):
#   cmake -S examples/cpp_controller -B build && cmake --build build
#   dualarm validate --scenario models/paper_rac.json --controller build/libpd_controller_cpp.so
cmake_minimum_required(VERSION 3.16)
project(dualarm_pd_controller_cpp LANGUAGES CXX)

add_library(pd_controller_cpp SHARED pd_controller.cpp)
target_include_directories(pd_controller_cpp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../../include)
target_compile_features(pd_controller_cpp PRIVATE cxx_std_17)
set_target_properties(pd_controller_cpp PROPERTIES CXX_EXTENSIONS OFF CXX_VISIBILITY_PRESET hidden)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(pd_controller_cpp PRIVATE -Wall -Wextra -Wpedantic)
endif()
