// Loading this library registers the plugin (also when loaded by path with
// mj_loadPluginLibrary, e.g. for `python -m mujoco.viewer`).
#include <mujoco/mjplugin.h>

#include "kirchhoff.h"

namespace clebsch::plugin {

mjPLUGIN_LIB_INIT(clebsch_kirchhoff) { Kirchhoff::RegisterPlugin(); }

}  // namespace clebsch::plugin
