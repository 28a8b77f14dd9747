#include "kirchhoff.h"

#include <algorithm>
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

// R a and R^T a for a row-major 3x3 R.
inline void Mul3(double res[3], const double R[9], const double a[3]) {
  for (int i = 0; i < 3; i++) res[i] = R[3 * i] * a[0] + R[3 * i + 1] * a[1] + R[3 * i + 2] * a[2];
}
inline void MulT3(double res[3], const double R[9], const double a[3]) {
  for (int i = 0; i < 3; i++) res[i] = R[i] * a[0] + R[3 + i] * a[1] + R[6 + i] * a[2];
}
inline double Dot6(const double a[6], const double b[6]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5];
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

    // the body moves with its own dofs and its ancestors' (through dof_parentid); the
    // fluid couples every pair of them, so MuJoCo's reduced mass matrix must keep the
    // entry (a "simple" body has a diagonal block with no room for it)
    int mover = b;
    while (mover > 0 && m->body_dofnum[mover] == 0) mover = m->body_parentid[mover];
    if (mover == 0) {
      mju_warning("%s: it is welded to the world, so the fluid cannot move it; give it a "
                  "joint or remove <plugin instance=\"%s\"/> from it", msg, iname ? iname : "");
      return nullptr;
    }
    for (int k = m->body_dofadr[mover] + m->body_dofnum[mover] - 1; k >= 0;
         k = m->dof_parentid[k]) {
      int depth = 0;
      for (int j = k; j >= 0; j = m->dof_parentid[j]) depth++;
      if (m->M_rownnz[k] != depth) {
        mju_warning("%s: MuJoCo keeps a diagonal mass matrix for this \"simple\" body, with "
                    "no room for the fluid's inertia; add simple=\"false\" to <body name=\"%s\">",
                    msg, bname ? bname : "");
        return nullptr;
      }
    }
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

namespace {

// The spatial inertia S = X^T Ma X of one body, added to S (rot, lin blocks), for X the
// map from a spatial twist (w, v_O) at the tree's reference point O (world frame) to nu
// in E: R is E -> world, r = c - O. With A = R diag(mu) R^T and B = R diag(lambda) R^T,
// S = [[B - [r]x A [r]x, [r]x A], [-A [r]x, A]]; since A is symmetric, A [r]x is
// -([r]x A)^T, and ([r]x A [r]x) has the rows (row_i([r]x A)) x r.
void AddSpatialInertia(double S[36], const double R[9], const double r[3],
                       const double added[6]) {
  double A[9], B[9];
  for (int i = 0; i < 3; i++) {
    for (int j = i; j < 3; j++) {
      double a = 0, b = 0;
      for (int k = 0; k < 3; k++) {
        double rr = R[3 * i + k] * R[3 * j + k];
        a += rr * added[k];
        b += rr * added[3 + k];
      }
      A[3 * i + j] = A[3 * j + i] = a;
      B[3 * i + j] = B[3 * j + i] = b;
    }
  }
  double rA[9];  // [r]x A, column by column
  for (int j = 0; j < 3; j++) {
    double col[3] = {A[j], A[3 + j], A[6 + j]}, out[3];
    Cross(out, r, col);
    for (int i = 0; i < 3; i++) rA[3 * i + j] = out[i];
  }
  for (int i = 0; i < 3; i++) {
    double rAr[3];
    Cross(rAr, rA + 3 * i, r);
    for (int j = 0; j < 3; j++) {
      S[6 * i + j] += B[3 * i + j] - rAr[j];
      S[6 * i + 3 + j] += rA[3 * i + j];
      S[6 * (3 + i) + j] += rA[3 * j + i];
      S[6 * (3 + i) + 3 + j] += A[3 * i + j];
    }
  }
}

// nu = X m for a spatial motion m = (w, v_O): (R^T (v_O + w x r), R^T w).
void ToFrame(double nu[6], const double R[9], const double r[3], const double motion[6]) {
  double lin[3];
  Cross(lin, motion, r);
  for (int i = 0; i < 3; i++) lin[i] += motion[3 + i];
  MulT3(nu, R, lin);
  MulT3(nu + 3, R, motion);
}

}  // namespace

void Kirchhoff::AddBodies(const mjModel* m, const mjData* d, Composite& c, bool forces) const {
  const bool gravity = !(m->opt.disableflags & mjDSBL_GRAVITY);
  for (const FluidBody& fb : bodies_) {
    double R[9], centre[3], r[3];
    const mjtNum* xmat = d->xmat + 9 * fb.body;
    const mjtNum* origin = d->subtree_com + 3 * m->body_rootid[fb.body];
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) {
        R[3 * i + j] = xmat[3 * i] * fb.rot[j] + xmat[3 * i + 1] * fb.rot[3 + j] +
                       xmat[3 * i + 2] * fb.rot[6 + j];
      }
    }
    Mul3(centre, xmat, fb.centre);
    for (int i = 0; i < 3; i++) r[i] = centre[i] + d->xpos[3 * fb.body + i] - origin[i];
    AddSpatialInertia(c.inertia.data() + 36 * fb.body, R, r, fb.added);
    if (!forces) continue;

    // the fluid's velocity-dependent wrench in E about the centre: Kirchhoff's
    // gyroscopic terms minus the added mass times the bias acceleration; buoyancy
    double nu[6], bias[6], impulse[6], wrench[6];
    ToFrame(nu, R, r, d->cvel + 6 * fb.body);
    ToFrame(bias, R, r, c.accel.data() + 6 * fb.body);
    for (int k = 0; k < 6; k++) impulse[k] = fb.added[k] * nu[k];
    Gyro(wrench, impulse, nu);
    for (int k = 0; k < 6; k++) wrench[k] -= fb.added[k] * bias[k];
    // f = X^T wrench: (r x F + T, F) with F, T the wrench turned to the world
    double F[3], T[3], rF[3];
    Mul3(F, R, wrench);
    Mul3(T, R, wrench + 3);
    if (buoyancy_ && gravity) {  // at the centre: a world force
      for (int i = 0; i < 3; i++) F[i] -= density_ * fb.volume * m->opt.gravity[i];
    }
    Cross(rF, r, F);
    double* f = c.force.data() + 6 * fb.body;
    for (int k = 0; k < 3; k++) {
      f[k] += rF[k] + T[k];
      f[3 + k] += F[k];
    }
  }
}

void Kirchhoff::AddFluid(const mjModel* m, const mjData* d, mjtNum* mass, mjtNum* qfrc) const {
  Composite& c = composite_;
  for (int b : c.bodies) {
    std::fill_n(c.inertia.data() + 36 * b, 36, 0.0);
    std::fill_n(c.force.data() + 6 * b, 6, 0.0);
  }
  if (qfrc) {
    // spatial acceleration at zero qacc, down the tree (as MuJoCo's RNE sums cdof_dot)
    for (int b : c.bodies) {
      double* acc = c.accel.data() + 6 * b;
      int parent = m->body_parentid[b];
      for (int k = 0; k < 6; k++) acc[k] = parent > 0 ? c.accel[6 * parent + k] : 0.0;
      for (int j = m->body_dofadr[b]; j < m->body_dofadr[b] + m->body_dofnum[b]; j++) {
        const mjtNum* cdot = d->cdof_dot + 6 * j;
        for (int k = 0; k < 6; k++) acc[k] += cdot[k] * d->qvel[j];
      }
    }
  }
  for (const Kirchhoff* k : all_) k->AddBodies(m, d, c, qfrc != nullptr);
  // composite: each body carries its subtree's fluid
  for (auto it = c.bodies.rbegin(); it != c.bodies.rend(); ++it) {
    int parent = m->body_parentid[*it];
    if (parent == 0) continue;
    double* to = c.inertia.data() + 36 * parent;
    const double* from = c.inertia.data() + 36 * *it;
    for (int k = 0; k < 36; k++) to[k] += from[k];
    for (int k = 0; k < 6; k++) c.force[6 * parent + k] += c.force[6 * *it + k];
  }
  // (J^T Ma J)_ij = cdof_i . S_sub(i) cdof_j for j an ancestor of i (MuJoCo's row i)
  for (int i : c.dofs) {
    int body = m->dof_bodyid[i];
    const mjtNum* cdof = d->cdof + 6 * i;
    const double* S = c.inertia.data() + 36 * body;
    double Sc[6];
    for (int k = 0; k < 6; k++) Sc[k] = Dot6(S + 6 * k, cdof);
    int adr = m->M_rowadr[i];
    for (int n = 0; n < m->M_rownnz[i]; n++) {
      mass[adr + n] += Dot6(d->cdof + 6 * m->M_colind[adr + n], Sc);
    }
    if (qfrc) qfrc[i] += Dot6(cdof, c.force.data() + 6 * body);
  }
}

void Kirchhoff::Compute(const mjModel* m, mjData* d) const {
  if (instance_ != instances_.front()) return;  // the first instance did every instance

  // rebuilt from the rigid bodies each time, so a stage run twice (finite differences,
  // mj_forwardSkip) never adds the fluid twice
  mj_makeM(m, d);
  AddFluid(m, d, d->M, d->qfrc_passive);
  mj_factorM(m, d);
  // the dual solvers' J M^-1 J^T and the exact constraint diagonal were made from the
  // rigid mass matrix in the position stage
  if (d->nefc) mj_projectConstraint(m, d);
}

void Kirchhoff::Prepare(const mjModel* m, const mjData* d) const {
  const auto* first = reinterpret_cast<const Kirchhoff*>(d->plugin_data[instances_.front()]);
  first->all_.clear();
  for (int i : instances_) {
    first->all_.push_back(reinterpret_cast<const Kirchhoff*>(d->plugin_data[i]));
  }
  Composite& c = first->composite_;
  std::vector<char> affected(m->nbody, 0);
  for (const Kirchhoff* k : first->all_) {
    for (const FluidBody& fb : k->bodies_) {
      for (int b = fb.body; b > 0; b = m->body_parentid[b]) affected[b] = 1;
    }
  }
  c.bodies.clear();
  c.dofs.clear();
  for (int b = 1; b < m->nbody; b++) {
    if (!affected[b]) continue;
    c.bodies.push_back(b);
    for (int k = 0; k < m->body_dofnum[b]; k++) c.dofs.push_back(m->body_dofadr[b] + k);
  }
  std::sort(c.dofs.begin(), c.dofs.end());
  c.inertia.assign(36 * m->nbody, 0.0);
  c.force.assign(6 * m->nbody, 0.0);
  c.accel.assign(6 * m->nbody, 0.0);
  first->SetInvweight0(m);
}

void Kirchhoff::SetInvweight0(const mjModel* m) const {
  // a scratch mjData at qpos0, as mj_setConst uses
  scratch_data = true;
  mjData* s = mj_makeData(m);
  scratch_data = false;
  if (!s) {
    mju_warning("clebsch.kirchhoff: no memory for a scratch mjData; contact softness stays "
                "that of the rigid bodies");
    return;
  }
  mj_kinematics(m, s);
  mj_comPos(m, s);
  mj_tendon(m, s);
  mj_makeM(m, s);
  AddFluid(m, s, s->M, nullptr);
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
    if (made->last()) made->Prepare(m, d);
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
