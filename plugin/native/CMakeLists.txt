# One shared library: the MuJoCo plugin clebsch.kirchhoff and the Python module
# clebsch.plugin._kirchhoff. It links the pinned mujoco wheel's libmujoco, found beside it.
Python_add_library(_kirchhoff MODULE WITH_SOABI kirchhoff.cc register.cc module.cc)
target_include_directories(_kirchhoff PRIVATE "${MUJOCO_INCLUDE_DIR}")
target_link_libraries(_kirchhoff PRIVATE "${MUJOCO_LIBRARY}")
target_compile_options(_kirchhoff PRIVATE -O2 -Wall)
set_target_properties(_kirchhoff PROPERTIES
  CXX_VISIBILITY_PRESET hidden
  INSTALL_RPATH "$ORIGIN/../mujoco"
  BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _kirchhoff DESTINATION clebsch/plugin)
