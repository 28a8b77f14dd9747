// Native inner loops of the steppers (bound to Python as integrators._native).
#include <pybind11/pybind11.h>

namespace py = pybind11;

PYBIND11_MODULE(_native, m) {
  m.doc() = "compiled stepper loops of clebsch";
  m.attr("abi_version") = 1;
}
