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

// res = mat * vec for a 6x6 row-major matrix.
void Mul6(double res[6], const double mat[36], const double vec[6]) {
  for (int i = 0; i < 6; i++) {
    double s = 0;
    for (int j = 0; j < 6; j++) s += mat[6 * i + j] * vec[j];
    res[i] = s;
  }
}

// Kirchhoff's gyroscopic terms for the impulse P = mat nu: (P x w, L x w + P x v).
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
                "wrench would never act", who.c_str());
    return nullptr;
  }

  std::vector<FluidBody> bodies;
  for (int b = 1; b < m->nbody; b++) {
    if (m->body_plugin[b] != instance) continue;
    const char* bname = mj_id2name(m, mjOBJ_BODY, b);
    std::string body = std::string("body '") + (bname ? bname : std::to_string(b).c_str()) + "'";
    const char* msg = body.c_str();

    if (m->body_jntnum[b] != 1 || m->jnt_type[m->body_jntadr[b]] != mjJNT_FREE) {
      mju_warning("%s: clebsch.kirchhoff needs a free joint as the body's only joint", msg);
      return nullptr;
    }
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
    if (!(m->body_mass[b] > 0)) {
      mju_warning("%s: clebsch.kirchhoff needs a positive body mass", msg);
      return nullptr;
    }

    FluidBody fb;
    fb.body = b;
    fb.geom = geom;
    fb.dof = m->jnt_dofadr[m->body_jntadr[b]];
    fb.mass = m->body_mass[b];
    fb.volume = 4.0 / 3.0 * kPi * r[0] * r[1] * r[2];
    mju_copy3(fb.centre, m->geom_pos + 3 * geom);
    mju_quat2Mat(fb.rot, m->geom_quat + 4 * geom);

    double mu[3], lambda[3];
    EllipsoidAddedMass(r, density, mu, lambda);
    for (int i = 0; i < 3; i++) {
      fb.added[i] = explicit_added[0] ? given[i] : mu[i];
      fb.added[3 + i] = explicit_added[1] ? given[3 + i] : lambda[i];
    }

    // centre of mass and inertia in E
    double rel[3], rinert[9], rei[9];
    mju_sub3(rel, m->body_ipos + 3 * b, fb.centre);
    mju_mulMatTVec3(fb.com, fb.rot, rel);
    mju_quat2Mat(rinert, m->body_iquat + 4 * b);
    mju_mulMatTMat(rei, fb.rot, rinert, 3, 3, 3);  // inertial frame -> E
    const mjtNum* I = m->body_inertia + 3 * b;
    const double* c = fb.com;
    double m0 = fb.mass, c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    double cx[9] = {0, -c[2], c[1], c[2], 0, -c[0], -c[1], c[0], 0};
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) {
        double inertia = 0;
        for (int k = 0; k < 3; k++) inertia += rei[3 * i + k] * I[k] * rei[3 * j + k];
        // parallel axes: I_c = I_com + m (|c|^2 1 - c c^T)
        inertia += m0 * ((i == j) * c2 - c[i] * c[j]);
        fb.rigid[6 * i + j] = m0 * (i == j);
        fb.rigid[6 * i + 3 + j] = -m0 * cx[3 * i + j];
        fb.rigid[6 * (3 + i) + j] = m0 * cx[3 * i + j];
        fb.rigid[6 * (3 + i) + 3 + j] = inertia;
      }
    }
    mju_copy(fb.chol, fb.rigid, 36);
    for (int i = 0; i < 6; i++) fb.chol[7 * i] += fb.added[i];
    if (mju_cholFactor(fb.chol, 6, 0) != 6) {
      mju_warning("%s: the mass matrix of body and fluid is not positive definite", msg);
      return nullptr;
    }
    bodies.push_back(fb);
  }
  if (bodies.empty()) {
    mju_warning("%s: no body uses it (add <plugin instance=\"%s\"/> inside a body)",
                who.c_str(), iname ? iname : "");
    return nullptr;
  }
  return std::unique_ptr<Kirchhoff>(new Kirchhoff(density, buoyancy, std::move(bodies)));
}

void Kirchhoff::Compute(const mjModel* m, mjData* d) const {
  double gravity[3] = {0, 0, 0};
  if (!(m->opt.disableflags & mjDSBL_GRAVITY)) mju_copy3(gravity, m->opt.gravity);

  for (const FluidBody& fb : bodies_) {
    const mjtNum* xmat = d->xmat + 9 * fb.body;  // body -> world
    const mjtNum* qvel = d->qvel + fb.dof;
    double rwe[9];                                // E -> world
    mju_mulMatMat(rwe, xmat, fb.rot, 3, 3, 3);

    // twist of the centre in E: free-joint linear velocity is world-frame
    double vb[3], wxc[3], vc[3], nu[6];
    mju_mulMatTVec3(vb, xmat, qvel);
    Cross(wxc, qvel + 3, fb.centre);
    mju_add3(vc, vb, wxc);
    mju_mulMatTVec3(nu, fb.rot, vc);
    mju_mulMatTVec3(nu + 3, fb.rot, qvel + 3);

    // wrench known from the state, in E about the centre: gravity at the centre of
    // mass, applied forces; buoyancy (a fluid force) at the centre
    double known[6] = {0, 0, 0, 0, 0, 0}, buoy[3] = {0, 0, 0}, g[3], tmp[3], tmp2[3];
    mju_mulMatTVec3(g, rwe, gravity);
    double weight = fb.mass * (1 - m->body_gravcomp[fb.body]);
    mju_scl3(known, g, weight);
    if (buoyancy_) mju_scl3(buoy, g, -density_ * fb.volume);
    const mjtNum* xfrc = d->xfrc_applied + 6 * fb.body;
    mju_mulMatTVec3(tmp, rwe, xfrc);
    mju_addTo3(known, tmp);
    Cross(known + 3, fb.com, known);
    mju_mulMatTVec3(tmp, rwe, xfrc + 3);
    mju_addTo3(known + 3, tmp);
    // generalized applied force at the free joint: world force at the body origin,
    // body-frame torque about it
    const mjtNum* qfa = d->qfrc_applied + fb.dof;
    double fa_b[3], ta_b[3];
    mju_mulMatTVec3(fa_b, xmat, qfa);
    Cross(tmp, fb.centre, fa_b);
    mju_sub3(ta_b, qfa + 3, tmp);
    mju_mulMatTVec3(tmp, fb.rot, fa_b);
    mju_addTo3(known, tmp);
    mju_mulMatTVec3(tmp2, fb.rot, ta_b);
    mju_addTo3(known + 3, tmp2);

    // Kirchhoff: (rigid + added) dnu/dt = gyro(total impulse) + known + buoyancy
    double impulse[6], rhs[6], acc[6];
    Mul6(impulse, fb.rigid, nu);
    for (int i = 0; i < 6; i++) impulse[i] += fb.added[i] * nu[i];
    Gyro(rhs, impulse, nu);
    for (int i = 0; i < 6; i++) rhs[i] += known[i];
    mju_addTo3(rhs, buoy);
    mju_cholSolve(acc, fb.chol, rhs, 6);

    // the fluid's share: buoyancy + gyro(added impulse) - added * dnu/dt
    double added_impulse[6], wrench[6];
    for (int i = 0; i < 6; i++) added_impulse[i] = fb.added[i] * nu[i];
    Gyro(wrench, added_impulse, nu);
    for (int i = 0; i < 6; i++) wrench[i] -= fb.added[i] * acc[i];
    mju_addTo3(wrench, buoy);

    // to the free joint: world force, body-frame torque about the body origin
    double fb_b[3], tb_b[3], f_w[3];
    mju_mulMatVec3(fb_b, fb.rot, wrench);
    mju_mulMatVec3(tb_b, fb.rot, wrench + 3);
    Cross(tmp, fb.centre, fb_b);
    mju_addTo3(tb_b, tmp);
    mju_mulMatVec3(f_w, xmat, fb_b);
    mjtNum* qfrc = d->qfrc_passive + fb.dof;
    mju_addTo3(qfrc, f_w);
    mju_addTo3(qfrc + 3, tb_b);
  }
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
    std::unique_ptr<Kirchhoff> k = Kirchhoff::Create(m, instance);
    if (!k) return -1;
    d->plugin_data[instance] = reinterpret_cast<uintptr_t>(k.release());
    return 0;
  };
  plugin.destroy = +[](mjData* d, int instance) {
    delete reinterpret_cast<Kirchhoff*>(d->plugin_data[instance]);
    d->plugin_data[instance] = 0;
  };
  plugin.reset = +[](const mjModel* m, mjtNum* plugin_state, void* plugin_data,
                     int instance) {};
  plugin.compute = +[](const mjModel* m, mjData* d, int instance, int capability_bit) {
    auto* k = reinterpret_cast<Kirchhoff*>(d->plugin_data[instance]);
    if (k) k->Compute(m, d);
  };
  mjp_registerPlugin(&plugin);
}

}  // namespace clebsch::plugin
