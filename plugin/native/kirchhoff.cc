#include "kirchhoff.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <mujoco/mujoco.h>

namespace clebsch::plugin {
namespace {

constexpr char kDensity[] = "density";
constexpr char kBuoyancy[] = "buoyancy";
constexpr char kMass[] = "mass";
constexpr char kInertia[] = "inertia";
constexpr double kPi = 3.14159265358979323846;

// Exactly n finite numbers separated by white space.
bool ParseNumbers(const char* text, int n, double* out) {
  const char* s = text;
  for (int i = 0; i < n; i++) {
    char* end = nullptr;
    out[i] = std::strtod(s, &end);
    if (end == s || !std::isfinite(out[i])) return false;
    s = end;
  }
  while (*s == ' ' || *s == '\t' || *s == '\n') s++;
  return *s == '\0';
}

bool Present(const char* text) { return text != nullptr && text[0] != '\0'; }

void Cross(double res[3], const double a[3], const double b[3]) {
  res[0] = a[1] * b[2] - a[2] * b[1];
  res[1] = a[2] * b[0] - a[0] * b[2];
  res[2] = a[0] * b[1] - a[1] * b[0];
}

// Kirchhoff's gyroscopic terms of the impulse (P, L) for the twist (v, w):
// (P x w, L x w + P x v).
void Gyro(double res[6], const double impulse[6], const double nu[6]) {
  double a[3], b[3];
  Cross(res, impulse, nu + 3);
  Cross(a, impulse + 3, nu + 3);
  Cross(b, impulse, nu);
  for (int i = 0; i < 3; i++) res[3 + i] = a[i] + b[i];
}

}  // namespace

double CarlsonRD(double x, double y, double z) {
  // Carlson (1995): duplication until the arguments agree to 1e-3, then the
  // fifth-order series (its error is below 1e-18 there).
  double sum = 0, fac = 1;
  double a = (x + y + 3 * z) / 5;
  for (int it = 0; it < 100; it++) {
    double dev = std::fmax(std::fabs(a - x), std::fmax(std::fabs(a - y), std::fabs(a - z)));
    if (dev < 1e-3 * std::fabs(a)) break;
    double sx = std::sqrt(x), sy = std::sqrt(y), sz = std::sqrt(z);
    double lam = sx * sy + sx * sz + sy * sz;
    sum += fac / (sz * (z + lam));
    fac *= 0.25;
    x = 0.25 * (x + lam);
    y = 0.25 * (y + lam);
    z = 0.25 * (z + lam);
    a = 0.25 * (a + lam);
  }
  double X = (a - x) / a, Y = (a - y) / a, Z = -(X + Y) / 3;
  double xy = X * Y, z2 = Z * Z;
  double e2 = xy - 6 * z2, e3 = (3 * xy - 8 * z2) * Z, e4 = 3 * (xy - z2) * z2,
         e5 = xy * z2 * Z;
  double series = 1 - 3 * e2 / 14 + e3 / 6 + 9 * e2 * e2 / 88 - 3 * e4 / 22 -
                  9 * e2 * e3 / 52 + 3 * e5 / 26;
  return fac * series / (a * std::sqrt(a)) + 3 * sum;
}

void EllipsoidAddedMass(const double r[3], double density, double mu[3], double lambda[3]) {
  double s[3] = {r[0] * r[0], r[1] * r[1], r[2] * r[2]};
  double prod = r[0] * r[1] * r[2];
  double rv = density * 4.0 / 3.0 * kPi * prod;
  double k[3];
  for (int i = 0; i < 3; i++) {
    k[i] = 2.0 / 3.0 * prod * CarlsonRD(s[(i + 1) % 3], s[(i + 2) % 3], s[i]);
  }
  for (int i = 0; i < 3; i++) {
    int j = (i + 1) % 3, l = (i + 2) % 3;
    // 2 - k_i = k_j + k_l and 2 dd + (s_j + s_l)(k_j - k_l) rewritten with 2 = sum(k):
    // no cancellation for a flat body (k_i -> 2)
    mu[i] = rv * k[i] / (k[j] + k[l]);
    double dd = s[j] - s[l];
    // a body of revolution about axis i does not set the fluid turning about it
    lambda[i] = dd == 0 ? 0
                        : rv / 5 * dd * dd * (k[l] - k[j]) / (k[i] * dd + 2 * k[j] * s[j] - 2 * k[l] * s[l]);
  }
}


namespace {

// The instances of clebsch.kirchhoff in m, ascending (the first one does the work).
std::vector<int> Instances(const mjModel* m, int instance) {
  std::vector<int> out;
  for (int i = 0; i < m->nplugin; i++) {
    if (m->plugin[i] == m->plugin[instance]) out.push_back(i);
  }
  return out;
}

// Set while the plugin makes a scratch mjData of its own model: its instances stay empty.
thread_local bool scratch_data = false;

}  // namespace

std::unique_ptr<Kirchhoff> Kirchhoff::Create(const mjModel* m, int instance) {
  const char* iname = mj_id2name(m, mjOBJ_PLUGIN, instance);
  std::string who = std::string("clebsch.kirchhoff instance '") + (iname ? iname : "") + "'";

  double density = 0;
  const char* text = mj_getPluginConfig(m, instance, kDensity);
  if (!Present(text)) {
    mju_warning("%s: the config key 'density' is required", who.c_str());
    return nullptr;
  }
  if (!ParseNumbers(text, 1, &density) || !(density > 0)) {
    mju_warning("%s: density must be a positive number, got '%s'", who.c_str(), text);
    return nullptr;
  }

  bool buoyancy = false;
  text = mj_getPluginConfig(m, instance, kBuoyancy);
  if (Present(text)) {
    if (!std::strcmp(text, "true")) {
      buoyancy = true;
    } else if (std::strcmp(text, "false")) {
      mju_warning("%s: buoyancy must be 'true' or 'false', got '%s'", who.c_str(), text);
      return nullptr;
    }
  }

  // explicit added mass and inertia replace the ellipsoid's
  bool explicit_added[2] = {false, false};
  double given[6];
  const char* keys[2] = {kMass, kInertia};
  for (int n = 0; n < 2; n++) {
    text = mj_getPluginConfig(m, instance, keys[n]);
    if (!Present(text)) continue;
    double* out = given + 3 * n;
    if (!ParseNumbers(text, 3, out) || out[0] < 0 || out[1] < 0 || out[2] < 0) {
      mju_warning("%s: %s must be three non-negative numbers, got '%s'", who.c_str(), keys[n],
                  text);
      return nullptr;
    }
    explicit_added[n] = true;
  }

  if ((m->opt.disableflags & mjDSBL_SPRING) && (m->opt.disableflags & mjDSBL_DAMPER)) {
    mju_warning("%s: passive forces are disabled (spring and damper flags), so the fluid "
                "would never act", who.c_str());
    return nullptr;
  }
  // both build or reorder the mass matrix before the passive stage, where the fluid's
  // inertia is added
  if (m->opt.enableflags & mjENBL_SLEEP) {
    mju_warning("%s: sleeping islands are not supported (the sleep flag is on)", who.c_str());
    return nullptr;
  }
  if (m->nflex > 0) {
    mju_warning("%s: models with flexes are not supported (their implicit metric is built "
                "from the mass matrix before the fluid's inertia is added)", who.c_str());
    return nullptr;
  }

  std::vector<FluidBody> bodies;
  for (int b = 1; b < m->nbody; b++) {
    if (m->body_plugin[b] != instance) continue;
    const char* bname = mj_id2name(m, mjOBJ_BODY, b);
    std::string body = std::string("body '") + (bname ? bname : std::to_string(b).c_str()) + "'";
    const char* msg = body.c_str();

    int geom = -1, nellipsoid = 0;
    for (int g = m->body_geomadr[b]; g < m->body_geomadr[b] + m->body_geomnum[b]; g++) {
      if (m->geom_type[g] == mjGEOM_ELLIPSOID) {
        geom = g;
        nellipsoid++;
      }
    }
    if (nellipsoid != 1) {
      mju_warning("%s: clebsch.kirchhoff needs exactly one ellipsoid geom, found %d", msg,
                  nellipsoid);
      return nullptr;
    }
    const mjtNum* r = m->geom_size + 3 * geom;
    if (!(r[0] > 0 && r[1] > 0 && r[2] > 0)) {
      mju_warning("%s: the ellipsoid's semi-axes must be positive, got %g %g %g", msg, r[0],
                  r[1], r[2]);
      return nullptr;
    }
    if (m->opt.density > 0) {
      mju_warning("%s: opt.density = %g > 0 makes MuJoCo's own fluid model act on it too "
                  "(double counting); set <option density=\"0\"/>", msg, m->opt.density);
      return nullptr;
    }

    FluidBody fb;
    fb.body = b;
    fb.geom = geom;
    fb.volume = 4.0 / 3.0 * kPi * r[0] * r[1] * r[2];
    mju_copy3(fb.centre, m->geom_pos + 3 * geom);
    mju_quat2Mat(fb.rot, m->geom_quat + 4 * geom);
    double mu[3], lambda[3];
    EllipsoidAddedMass(r, density, mu, lambda);
    for (int i = 0; i < 3; i++) {
      fb.added[i] = explicit_added[0] ? given[i] : mu[i];
      fb.added[3 + i] = explicit_added[1] ? given[3 + i] : lambda[i];
    }

    // the dofs that move the body: its own and its ancestors', through dof_parentid
    int mover = b;
    while (mover > 0 && m->body_dofnum[mover] == 0) mover = m->body_parentid[mover];
    if (mover == 0) {
      mju_warning("%s: it is welded to the world, so the fluid cannot move it; give it a "
                  "joint or remove <plugin instance=\"%s\"/> from it", msg, iname ? iname : "");
      return nullptr;
    }
    for (int k = m->body_dofadr[mover] + m->body_dofnum[mover] - 1; k >= 0;
         k = m->dof_parentid[k]) {
      fb.dofs.insert(fb.dofs.begin(), k);
    }
    // J^T Ma J couples every pair of them: MuJoCo's reduced mass matrix must keep the
    // entry (a "simple" body has a diagonal block with no room for it)
    for (size_t i = 0; i < fb.dofs.size(); i++) {
      int row = fb.dofs[i];
      const int* cols = m->M_colind + m->M_rowadr[row];
      int ncol = m->M_rownnz[row], at = 0;
      for (size_t j = 0; j <= i; j++) {
        while (at < ncol && cols[at] != fb.dofs[j]) at++;
        if (at == ncol) {
          mju_warning("%s: MuJoCo keeps a diagonal mass matrix for this \"simple\" body, with "
                      "no room for the fluid's inertia; add simple=\"false\" to <body name=\"%s\">",
                      msg, bname ? bname : "");
          return nullptr;
        }
        fb.madr.push_back(m->M_rowadr[row] + at);
      }
    }
    fb.jac.assign(6 * fb.dofs.size(), 0.0);
    bodies.push_back(std::move(fb));
  }
  if (bodies.empty()) {
    mju_warning("%s: no body uses it (add <plugin instance=\"%s\"/> inside a body)",
                who.c_str(), iname ? iname : "");
    return nullptr;
  }
  return std::unique_ptr<Kirchhoff>(
      new Kirchhoff(instance, Instances(m, instance), density, buoyancy, std::move(bodies)));
}

void Kirchhoff::AddMass(const mjModel* m, const mjData* d, mjtNum* mass) const {
  for (const FluidBody& fb : bodies_) {
    // E -> world, and the centre relative to the point MuJoCo's cdof refer to
    double rwe[9], centre[3], offset[3];
    const mjtNum* xmat = d->xmat + 9 * fb.body;
    mju_mulMatMat(rwe, xmat, fb.rot, 3, 3, 3);
    mju_mulMatVec3(centre, xmat, fb.centre);
    mju_addTo3(centre, d->xpos + 3 * fb.body);
    mju_sub3(offset, centre, d->subtree_com + 3 * m->body_rootid[fb.body]);

    // column k of the Jacobian: the twist of E, (v, w) in E, per unit velocity of dof k
    size_t n = fb.dofs.size();
    for (size_t k = 0; k < n; k++) {
      const mjtNum* cdof = d->cdof + 6 * fb.dofs[k];  // (rot, lin) at the reference point
      double lin[3];
      Cross(lin, cdof, offset);
      mju_addTo3(lin, cdof + 3);
      mju_mulMatTVec3(fb.jac.data() + 6 * k, rwe, lin);
      mju_mulMatTVec3(fb.jac.data() + 6 * k + 3, rwe, cdof);
    }

    const double* jac = fb.jac.data();
    const int* adr = fb.madr.data();
    for (size_t i = 0; i < n; i++) {
      double scaled[6];
      for (int r = 0; r < 6; r++) scaled[r] = fb.added[r] * jac[6 * i + r];
      for (size_t j = 0; j <= i; j++) mass[*adr++] += mju_dot(scaled, jac + 6 * j, 6);
    }
  }
}

void Kirchhoff::AddForce(const mjModel* m, const mjData* d, mjtNum* qfrc) const {
  double gravity[3] = {0, 0, 0};
  if (!(m->opt.disableflags & mjDSBL_GRAVITY)) mju_copy3(gravity, m->opt.gravity);

  for (const FluidBody& fb : bodies_) {
    const double* jac = fb.jac.data();
    size_t n = fb.dofs.size();

    // the twist nu = J qvel, and a_bias = dJ/dt qvel: the spatial acceleration at zero
    // qacc (MuJoCo's cdof_dot, as its RNE sums them), moved to the centre, in E
    double nu[6] = {0, 0, 0, 0, 0, 0}, spatial[6] = {0, 0, 0, 0, 0, 0};
    for (size_t k = 0; k < n; k++) {
      double qvel = d->qvel[fb.dofs[k]];
      mju_addToScl(nu, jac + 6 * k, qvel, 6);
      mju_addToScl(spatial, d->cdof_dot + 6 * fb.dofs[k], qvel, 6);
    }
    double rwe[9], centre[3], offset[3], lin[3], bias[6];
    const mjtNum* xmat = d->xmat + 9 * fb.body;
    mju_mulMatMat(rwe, xmat, fb.rot, 3, 3, 3);
    mju_mulMatVec3(centre, xmat, fb.centre);
    mju_addTo3(centre, d->xpos + 3 * fb.body);
    mju_sub3(offset, centre, d->subtree_com + 3 * m->body_rootid[fb.body]);
    Cross(lin, spatial, offset);
    mju_addTo3(lin, spatial + 3);
    mju_mulMatTVec3(bias, rwe, lin);
    mju_mulMatTVec3(bias + 3, rwe, spatial);

    // the fluid's velocity-dependent wrench in E about the centre: Kirchhoff's
    // gyroscopic terms minus the added mass times the bias acceleration; buoyancy
    double impulse[6], wrench[6];
    for (int r = 0; r < 6; r++) impulse[r] = fb.added[r] * nu[r];
    Gyro(wrench, impulse, nu);
    for (int r = 0; r < 6; r++) wrench[r] -= fb.added[r] * bias[r];
    if (buoyancy_) {
      double lift[3];
      mju_scl3(lift, gravity, -density_ * fb.volume);
      double lift_e[3];
      mju_mulMatTVec3(lift_e, rwe, lift);
      mju_addTo3(wrench, lift_e);
    }
    for (size_t k = 0; k < n; k++) qfrc[fb.dofs[k]] += mju_dot(jac + 6 * k, wrench, 6);
  }
}

void Kirchhoff::Compute(const mjModel* m, mjData* d) const {
  if (instance_ != instances_.front()) return;  // the first instance did every instance

  // rebuilt from the rigid bodies each time, so a stage run twice (finite differences,
  // mj_forwardSkip) never adds the fluid twice
  mj_makeM(m, d);
  for (int i : instances_) {
    auto* k = reinterpret_cast<const Kirchhoff*>(d->plugin_data[i]);
    if (k) k->AddMass(m, d, d->M);
  }
  mj_factorM(m, d);
  // the dual solvers' J M^-1 J^T and the exact constraint diagonal were made from the
  // rigid mass matrix in the position stage
  if (d->nefc) mj_projectConstraint(m, d);
  for (int i : instances_) {
    auto* k = reinterpret_cast<const Kirchhoff*>(d->plugin_data[i]);
    if (k) k->AddForce(m, d, d->qfrc_passive);
  }
}

void Kirchhoff::SetInvweight0(const mjModel* m, const mjData* d) const {
  // a scratch mjData at qpos0, as mj_setConst uses
  scratch_data = true;
  mjData* s = mj_makeData(m);
  scratch_data = false;
  mj_kinematics(m, s);
  mj_comPos(m, s);
  mj_tendon(m, s);
  mj_makeM(m, s);
  for (int i : instances_) {
    auto* k = reinterpret_cast<const Kirchhoff*>(d->plugin_data[i]);
    if (k) k->AddMass(m, s, s->M);
  }
  mj_factorM(m, s);

  int nv = m->nv;
  std::vector<mjtNum> jac(6 * nv), sol(6 * nv);
  double A[36];
  auto* model = const_cast<mjModel*>(m);  // written once per mjData, the same values each time
  auto set = [](mjtNum* field, double value) {
    if (*field != value) *field = value;
  };
  // mean inverse inertia of each body at its centre of mass (translation, rotation)
  for (int b = 1; b < m->nbody; b++) {
    if (m->body_dofnum[m->body_weldid[b]] == 0 || m->body_simple[b] == 2) continue;
    mj_jacBodyCom(m, s, jac.data(), jac.data() + 3 * nv, b);
    mj_solveM(m, s, sol.data(), jac.data(), 6);
    mju_mulMatMatT(A, jac.data(), sol.data(), 6, nv, 6);
    set(model->body_invweight0 + 2 * b, (A[0] + A[7] + A[14]) / 3);
    set(model->body_invweight0 + 2 * b + 1, (A[21] + A[28] + A[35]) / 3);
  }
  // mean inverse inertia of each joint
  for (int j = 0; j < m->njnt; j++) {
    if (m->body_simple[m->jnt_bodyid[j]] == 2) continue;
    int adr = m->jnt_dofadr[j];
    int num = m->jnt_type[j] == mjJNT_FREE ? 6 : m->jnt_type[j] == mjJNT_BALL ? 3 : 1;
    mju_zero(jac.data(), num * nv);
    for (int i = 0; i < num; i++) jac[i * nv + adr + i] = 1;
    mj_solveM(m, s, sol.data(), jac.data(), num);
    mju_mulMatMatT(A, jac.data(), sol.data(), num, nv, num);
    if (num == 6) {
      for (int i = 0; i < 3; i++) set(model->dof_invweight0 + adr + i, (A[0] + A[7] + A[14]) / 3);
      for (int i = 3; i < 6; i++) {
        set(model->dof_invweight0 + adr + i, (A[21] + A[28] + A[35]) / 3);
      }
    } else if (num == 3) {
      for (int i = 0; i < 3; i++) set(model->dof_invweight0 + adr + i, (A[0] + A[4] + A[8]) / 3);
    } else {
      set(model->dof_invweight0 + adr, A[0]);
    }
  }
  // each tendon's inverse inertia along its length
  for (int t = 0; t < m->ntendon; t++) {
    mju_sparse2dense(jac.data(), s->ten_J, 1, nv, m->ten_J_rownnz + t, m->ten_J_rowadr + t,
                     m->ten_J_colind);
    mj_solveM(m, s, sol.data(), jac.data(), 1);
    set(model->tendon_invweight0 + t, mju_dot(jac.data(), sol.data(), nv));
  }
  mj_deleteData(s);
}

void Kirchhoff::RegisterPlugin() {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = "clebsch.kirchhoff";
  plugin.capabilityflags |= mjPLUGIN_PASSIVE;

  static const char* attributes[] = {kDensity, kBuoyancy, kMass, kInertia};
  plugin.nattribute = sizeof(attributes) / sizeof(attributes[0]);
  plugin.attributes = attributes;
  plugin.nstate = +[](const mjModel* m, int instance) { return 0; };

  plugin.init = +[](const mjModel* m, mjData* d, int instance) {
    d->plugin_data[instance] = 0;
    if (scratch_data) return 0;
    std::unique_ptr<Kirchhoff> k = Kirchhoff::Create(m, instance);
    if (!k) return -1;
    const Kirchhoff* made = k.get();
    d->plugin_data[instance] = reinterpret_cast<uintptr_t>(k.release());
    // once every instance exists: contact softness from body and fluid together
    if (made->last()) made->SetInvweight0(m, d);
    return 0;
  };
  plugin.destroy = +[](mjData* d, int instance) {
    delete reinterpret_cast<Kirchhoff*>(d->plugin_data[instance]);
    d->plugin_data[instance] = 0;
  };
  plugin.reset = +[](const mjModel* m, mjtNum* plugin_state, void* plugin_data,
                     int instance) {};
  plugin.compute = +[](const mjModel* m, mjData* d, int instance, int capability_bit) {
    auto* k = reinterpret_cast<const Kirchhoff*>(d->plugin_data[instance]);
    if (k) k->Compute(m, d);
  };
  mjp_registerPlugin(&plugin);
}

}  // namespace clebsch::plugin
