// The same library is the Python extension module plugin._kirchhoff: importing it
// loads it, and loading it registers the plugin. The module also exposes the
// native added-mass formulas, so that tests can hold them against scipy.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <mujoco/mujoco.h>

#include "kirchhoff.h"

namespace {

PyObject* AddedMass(PyObject* self, PyObject* args) {
  double r[3], density;
  if (!PyArg_ParseTuple(args, "(ddd)d", &r[0], &r[1], &r[2], &density)) return nullptr;
  double mu[3], lambda[3];
  clebsch::plugin::EllipsoidAddedMass(r, density, mu, lambda);
  return Py_BuildValue("((ddd)(ddd))", mu[0], mu[1], mu[2], lambda[0], lambda[1], lambda[2]);
}

PyObject* CarlsonRD(PyObject* self, PyObject* args) {
  double x, y, z;
  if (!PyArg_ParseTuple(args, "ddd", &x, &y, &z)) return nullptr;
  return PyFloat_FromDouble(clebsch::plugin::CarlsonRD(x, y, z));
}

PyObject* PluginSlot(PyObject* self, PyObject* args) {
  int slot = -1;
  if (!mjp_getPlugin("clebsch.kirchhoff", &slot)) {
    PyErr_SetString(PyExc_RuntimeError, "clebsch.kirchhoff is not registered");
    return nullptr;
  }
  return PyLong_FromLong(slot);
}

PyMethodDef kMethods[] = {
    {"plugin_slot", PluginSlot, METH_NOARGS,
     "plugin_slot() -> the registry slot of clebsch.kirchhoff (as in MjModel.plugin)"},
    {"added_mass", AddedMass, METH_VARARGS,
     "added_mass((r1, r2, r3), density) -> ((mu1, mu2, mu3), (lambda1, lambda2, lambda3))"},
    {"carlson_rd", CarlsonRD, METH_VARARGS, "carlson_rd(x, y, z) -> R_D(x, y, z)"},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_kirchhoff",
                       "The clebsch.kirchhoff MuJoCo plugin (registered on load).", -1,
                       kMethods};

}  // namespace

PyMODINIT_FUNC PyInit__kirchhoff(void) { return PyModule_Create(&kModule); }
