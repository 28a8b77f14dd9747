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
// semi-axes; a twist nu = (v, w) or a wrench is (linear, angular) in E, about the centre.
struct FluidBody {
  int body = -1;
  int geom = -1;
  double centre[3];           // centre of the ellipsoid in the body frame
  double rot[9];              // E -> body frame
  double volume = 0;          // ellipsoid volume
  double added[6];            // diagonal added mass (mu, lambda) in E
};

// The fluid of a body seen by MuJoCo: a spatial inertia S = X^T Ma X and a spatial force
// f = X^T (gyro(Ma nu, nu) - Ma a_bias + buoyancy), both (rot, lin) in the world frame
// about the tree's reference point (as MuJoCo's cdof), X the map from a spatial twist
// there to nu. Summed over subtrees like MuJoCo's composite inertias, they give
// J^T Ma J and J^T wrench of every body at once.
struct Composite {
  std::vector<int> bodies;     // fluid bodies and their ancestors, ascending
  std::vector<int> dofs;       // the dofs of those bodies, ascending
  std::vector<double> inertia; // nbody x 36 (scratch)
  std::vector<double> force;   // nbody x 6 (scratch)
  std::vector<double> accel;   // nbody x 6: spatial acceleration at zero qacc (scratch)
};

class Kirchhoff {
 public:
  // Returns null (after a warning naming the body) on a bad configuration.
  static std::unique_ptr<Kirchhoff> Create(const mjModel* m, int instance);

  // Called by the last instance when every instance exists (d->plugin_data): the first
  // instance gathers them all and sets the model's invweight0 to body plus fluid.
  void Prepare(const mjModel* m, const mjData* d) const;
  bool last() const { return instance_ == instances_.back(); }

  // The first instance adds the fluid of every instance to d->M, refactors it and adds
  // the velocity-dependent fluid forces to d->qfrc_passive.
  void Compute(const mjModel* m, mjData* d) const;

  static void RegisterPlugin();

 private:
  Kirchhoff(int instance, std::vector<int> instances, double density, bool buoyancy,
            std::vector<FluidBody> bodies)
      : instance_(instance), instances_(std::move(instances)), density_(density),
        buoyancy_(buoyancy), bodies_(std::move(bodies)) {}

  // This instance's bodies into the composite's per-body inertia (and force, with
  // `forces`: needs d->cvel and the composite's accel).
  void AddBodies(const mjModel* m, const mjData* d, Composite& composite, bool forces) const;
  // Every instance's fluid: J^T Ma J added to `mass` (d->M's layout) and, with `qfrc`,
  // the forces added to it.
  void AddFluid(const mjModel* m, const mjData* d, mjtNum* mass, mjtNum* qfrc) const;
  void SetInvweight0(const mjModel* m) const;

  int instance_;
  std::vector<int> instances_;  // every clebsch.kirchhoff instance of the model, ascending
  double density_;
  bool buoyancy_;
  std::vector<FluidBody> bodies_;
  mutable std::vector<const Kirchhoff*> all_;  // the first instance: every instance
  mutable Composite composite_;                // the first instance: the work space
};

}  // namespace clebsch::plugin

#endif  // CLEBSCH_PLUGIN_KIRCHHOFF_H_
