cmake_minimum_required(VERSION 3.18)
project(clebsch LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

# The pinned mujoco wheel ships the headers and the shared library the plugin links to.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))"
  OUTPUT_VARIABLE MUJOCO_PY_DIR OUTPUT_STRIP_TRAILING_WHITESPACE
  COMMAND_ERROR_IS_FATAL ANY)
file(GLOB MUJOCO_LIBRARY "${MUJOCO_PY_DIR}/libmujoco.so*")
list(GET MUJOCO_LIBRARY 0 MUJOCO_LIBRARY)
set(MUJOCO_INCLUDE_DIR "${MUJOCO_PY_DIR}/include")
message(STATUS "mujoco: ${MUJOCO_INCLUDE_DIR} ${MUJOCO_LIBRARY}")

foreach(part integrators/native plugin/native invariants/native)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt")
    add_subdirectory(${part})
  endif()
endforeach()
