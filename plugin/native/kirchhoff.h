// The clebsch.kirchhoff passive-force plugin: the exact fluid wrench on a free
// ellipsoid in an ideal fluid (Kirchhoff's equations, CONVENTIONS.md sec. 4).
#ifndef CLEBSCH_PLUGIN_KIRCHHOFF_H_
#define CLEBSCH_PLUGIN_KIRCHHOFF_H_

#include <memory>
#include <vector>

#include <mujoco/mjdata.h>
#include <mujoco/mjmodel.h>
#include <mujoco/mjtype.h>

namespace clebsch::plugin {

// Carlson's symmetric elliptic integral of the second kind, R_D(x, y, z).
double CarlsonRD(double x, double y, double z);

// Added masses mu and added inertias lambda of an ellipsoid (Lamb, sec. 114).
void EllipsoidAddedMass(const double semi_axes[3], double density, double mu[3],
                        double lambda[3]);

// One body moved by the plugin. Frame E: origin the centre of the ellipsoid, axes
// its semi-axes; every 6-vector is (linear, angular) in E, about the centre.
struct FluidBody {
  int body = -1;
  int geom = -1;
  int dof = -1;
  double centre[3];     // centre of the ellipsoid in the body frame
  double rot[9];        // E -> body frame
  double com[3];        // centre of mass in E
  double mass = 0;      // body mass
  double volume = 0;    // ellipsoid volume
  double added[6];      // diagonal added mass (mu, lambda) in E
  double rigid[36];     // body's own 6x6 inertia about the centre in E
  double chol[36];      // Cholesky factor of rigid + added
};

class Kirchhoff {
 public:
  // Returns null (after a warning naming the body) on a bad configuration.
  static std::unique_ptr<Kirchhoff> Create(const mjModel* m, int instance);

  // Adds the fluid wrench of every body of the instance to d->qfrc_passive.
  void Compute(const mjModel* m, mjData* d) const;

  static void RegisterPlugin();

 private:
  Kirchhoff(double density, bool buoyancy, std::vector<FluidBody> bodies)
      : density_(density), buoyancy_(buoyancy), bodies_(std::move(bodies)) {}

  double density_;
  bool buoyancy_;
  std::vector<FluidBody> bodies_;
};

}  // namespace clebsch::plugin

#endif  // CLEBSCH_PLUGIN_KIRCHHOFF_H_
