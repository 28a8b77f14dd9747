pybind11_add_module(_native MODULE native.cpp)
# no FMA contraction: every instruction set and lane width gives the same numbers
target_compile_options(_native PRIVATE -O3 -fno-math-errno -ffp-contract=off -Wno-psabi)
install(TARGETS _native DESTINATION clebsch/integrators)
