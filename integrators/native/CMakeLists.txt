pybind11_add_module(_native MODULE native.cpp)
target_compile_options(_native PRIVATE -O3 -fno-math-errno)
install(TARGETS _native DESTINATION integrators)
