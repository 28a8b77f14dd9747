// The clebsch.kirchhoff passive-force plugin: the exact added-mass (Kirchhoff) forces of
// an ideal fluid on ellipsoid bodies of any kinematic tree (docs/conventions.md, "The
// passive stage"). The fluid's inertia goes into MuJoCo's mass matrix, so actuators,
// contacts, joints and every integrator see body and fluid together.
#ifndef CLEBSCH_PLUGIN_KIRCHHOFF_H_
#define CLEBSCH_PLUGIN_KIRCHHOFF_H_

#include <memory>
#include <utility>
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

// One body the fluid acts on. Frame E: origin the centre of the ellipsoid, axes its
// semi-axes; every 6-vector is (linear, angular) in E, about the centre.
struct FluidBody {
  int body = -1;
  int geom = -1;
  double centre[3];           // centre of the ellipsoid in the body frame
  double rot[9];              // E -> body frame
  double volume = 0;          // ellipsoid volume
  double added[6];            // diagonal added mass (mu, lambda) in E
  std::vector<int> dofs;      // the dofs that move the body, ascending
  std::vector<int> madr;      // address in d->M of (dofs[i], dofs[j]), j <= i, row by row
  mutable std::vector<double> jac;  // 6 x dofs.size(): twist of E per dof (scratch)
};

class Kirchhoff {
 public:
  // Returns null (after a warning naming the body) on a bad configuration.
  static std::unique_ptr<Kirchhoff> Create(const mjModel* m, int instance);

  // The first instance of a model adds the fluid of every instance to d->M, refactors
  // it and adds the velocity-dependent fluid forces to d->qfrc_passive.
  void Compute(const mjModel* m, mjData* d) const;

  // Sets the model's invweight0 (contact and constraint softness) to those of body and
  // fluid at qpos0, as mj_setConst computes them for the rigid bodies.
  // Called by the last instance, once all exist (d->plugin_data).
  void SetInvweight0(const mjModel* m, const mjData* d) const;
  bool last() const { return instance_ == instances_.back(); }

  static void RegisterPlugin();

 private:
  Kirchhoff(int instance, std::vector<int> instances, double density, bool buoyancy,
            std::vector<FluidBody> bodies)
      : instance_(instance), instances_(std::move(instances)), density_(density),
        buoyancy_(buoyancy), bodies_(std::move(bodies)) {}

  // The twists' Jacobians of this instance's bodies (into FluidBody::jac), and J^T Ma J
  // added to M (`mass`, d->M's layout).
  void AddMass(const mjModel* m, const mjData* d, mjtNum* mass) const;
  // J^T (gyro(Ma nu, nu) - Ma a_bias + buoyancy) added to qfrc, after AddMass.
  void AddForce(const mjModel* m, const mjData* d, mjtNum* qfrc) const;

  int instance_;
  std::vector<int> instances_;  // every clebsch.kirchhoff instance of the model, ascending
  double density_;
  bool buoyancy_;
  std::vector<FluidBody> bodies_;
};

}  // namespace clebsch::plugin

#endif  // CLEBSCH_PLUGIN_KIRCHHOFF_H_
