/* qproll.flexure: the plant's flexure law and slip measure as a MuJoCo engine plugin.
 *
 * This file is compiled together with the casadi-generated C of the law (sim/flexure.py, one finger:
 * F = -K log(T_f0f), tau = J_q^T F on the 3 slide + 3 hinge flexure joints), so the law has one
 * definition. sim/flexure_plugin.py builds and loads the library and attaches the instance.
 *
 * Model layout the plugin relies on (checked in init):
 *   - every body whose `plugin` is this instance is a fingertip with exactly 6 joints, 3 slides then
 *     3 hinges (the flexure chart of sim/flexure.py);
 *   - its body user data holds K (6x6 in {f0}, column-major, 36 numbers) then the object body id.
 *
 * Per physics step:
 *   - compute (passive stage): adds tau of every fingertip to qfrc_passive, from the qpos of the step;
 *   - advance (after the constraint solve), over the dome-object contacts of fingertip i:
 *     slip_i += |tangential relative velocity| dt, read from efc_vel (the tangential rows of an
 *     elliptic-cone contact are the relative surface velocity along the contact tangents); and the
 *     step's contact state for the tactile sensors: contact present, and nu_f, the unit normal of
 *     the deepest contact pointing from the dome into the object, in the fingertip frame {f} (the
 *     tactile sensor's contact location); it keeps its last value while there is no contact.
 *   - the sensor captures (also in advance, while enabled): each sensor (one tactile sensor per
 *     fingertip, then the object-pose tracker) has a frame clock t_k = phase + k period; at the first
 *     step that ends at or after the next due time, the true state is copied into the sensor's ring
 *     slot (count mod QP_RING) and the clock moves on, with the same floating-point operations as
 *     sim/sensors.py's _FrameClock. A tactile capture holds the step's end time, the deflection X =
 *     log(T_f0f) (omega, v) and T_f0f (4x4 row-major) of the law at the step's new qpos, nu_f and the
 *     contact flag of this step; a vision capture the step's end time and the object's xpos, xmat
 *     (the step's kinematics, as the plant's Python capture reads them). The plant draws the noise and
 *     forms the frames from these in Python, between calls of mj_step.
 * Plugin state, fingertips in the order of their body ids (n of them):
 *   [0, n) slip integral [m] | [n, 2n) contact present (0/1) | [2n, 5n) nu_f (x, y, z)
 *   | capture header: enabled (0/1), captures made in total
 *   | n + 1 clocks: period [s], phase [s], k, next due time [s], captures made
 *   | n tactile rings of QP_RING slots of QP_TACTILE_SLOT | one vision ring of QP_RING x QP_VISION_SLOT;
 * reset: slip 0, no contact, nu_f = the dome apex (0, 0, 1), captures disabled, everything else 0.
 */

#include <math.h>
#include <stddef.h>

#include <mujoco/mujoco.h>

#ifndef QP_FLEXURE_SZ_W
#error "QP_FLEXURE_SZ_W (the casadi work size) must be defined"
#endif

#define QP_K_SIZE 36
/* outputs of the law: tau, then readings the plugin does not use (left NULL, so not computed) */
#define QP_LAW_MAX_OUT 8
#define QP_NUSER (QP_K_SIZE + 1)

int qproll_flexure_law(const double** arg, double** res, long long int* iw, double* w, int mem);
long long int qproll_flexure_law_n_out(void);

static int is_tip(const mjModel* m, int body, int instance) { return m->body_plugin[body] == instance; }

static int n_tips(const mjModel* m, int instance) {
  int n = 0;
  for (int b = 0; b < m->nbody; b++) n += is_tip(m, b, instance);
  return n;
}

/* slot of a fingertip body in the plugin state (its rank among the instance's tips) */
static int tip_slot(const mjModel* m, int body, int instance) {
  int k = 0;
  for (int b = 0; b < body; b++) k += is_tip(m, b, instance);
  return k;
}

#define QP_STATE_PER_TIP 5
#define QP_MAX_TIPS 64
/* captures: ring slots per sensor (sim/flexure_plugin.py CAPTURE_RING), slot and clock sizes */
#define QP_RING 16
#define QP_TACTILE_SLOT 27 /* t, X (6), T_f0f (16), nu_f (3), contact */
#define QP_VISION_SLOT 13  /* t, xpos (3), xmat (9) */
#define QP_CLOCK 5         /* period, phase, k, next due, count */
#define QP_HEADER 2        /* enabled, total count */
/* the margin of sim/sensors.py's _TIME_EPS_S */
#define QP_TIME_EPS 1e-9

static int nstate(const mjModel* m, int instance) {
  int n = n_tips(m, instance);
  return QP_STATE_PER_TIP * n + QP_HEADER + QP_CLOCK * (n + 1) +
         QP_RING * (QP_TACTILE_SLOT * n + QP_VISION_SLOT);
}

static int init(const mjModel* m, mjData* d, int instance) {
  (void)d;
  if (n_tips(m, instance) > QP_MAX_TIPS) {
    mju_warning("qproll.flexure: too many fingertips on one instance");
    return -1;
  }
  if (qproll_flexure_law_n_out() > QP_LAW_MAX_OUT || qproll_flexure_law_n_out() < 4) {
    mju_warning("qproll.flexure: the law must have 4 to QP_LAW_MAX_OUT outputs (tau, F, T_f0f, X, ...)");
    return -1;
  }
  if (m->nuser_body < QP_NUSER) {
    mju_warning("qproll.flexure: body user data must hold K (36) and the object body id");
    return -1;
  }
  for (int b = 0; b < m->nbody; b++) {
    if (!is_tip(m, b, instance)) continue;
    int j = m->body_jntadr[b];
    if (m->body_jntnum[b] != 6) {
      mju_warning("qproll.flexure: a fingertip body needs exactly 6 flexure joints");
      return -1;
    }
    for (int k = 0; k < 6; k++) {
      int want = k < 3 ? mjJNT_SLIDE : mjJNT_HINGE;
      if (m->jnt_type[j + k] != want || m->jnt_qposadr[j + k] != m->jnt_qposadr[j] + k ||
          m->jnt_dofadr[j + k] != m->jnt_dofadr[j] + k) {
        mju_warning("qproll.flexure: flexure joints must be 3 slides then 3 hinges, contiguous");
        return -1;
      }
    }
    int obj = (int)m->body_user[b * m->nuser_body + QP_K_SIZE];
    if (obj < 0 || obj >= m->nbody) {
      mju_warning("qproll.flexure: the object body id in the body user data is out of range");
      return -1;
    }
  }
  return 0;
}

static void reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  (void)plugin_data;
  int n = n_tips(m, instance);
  for (int i = 0; i < nstate(m, instance); i++) plugin_state[i] = 0.0;
  for (int i = 0; i < n; i++) plugin_state[2 * n + 3 * i + 2] = 1.0;
}

static void compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  if (!(capability_bit & mjPLUGIN_PASSIVE)) return;
  double tau[6];
  double w[QP_FLEXURE_SZ_W + 1];
  const double* arg[2];
  double* res[QP_LAW_MAX_OUT] = {tau};
  for (int b = 0; b < m->nbody; b++) {
    if (!is_tip(m, b, instance)) continue;
    int j = m->body_jntadr[b];
    arg[0] = d->qpos + m->jnt_qposadr[j];
    arg[1] = m->body_user + b * m->nuser_body;
    qproll_flexure_law(arg, res, NULL, w, 0);
    mjtNum* out = d->qfrc_passive + m->jnt_dofadr[j];
    for (int k = 0; k < 6; k++) out[k] += tau[k];
  }
}

/* the fingertip of `instance` in a dome-object contact between bodies b1 and b2, or -1 */
static int contact_tip(const mjModel* m, int b1, int b2, int instance) {
  if (is_tip(m, b1, instance) && (int)m->body_user[b1 * m->nuser_body + QP_K_SIZE] == b2) return b1;
  if (is_tip(m, b2, instance) && (int)m->body_user[b2 * m->nuser_body + QP_K_SIZE] == b1) return b2;
  return -1;
}

/* whether the clock is due at t; if so, move it past t (sim/sensors.py _FrameClock.advance) */
static int clock_due(mjtNum* clock, mjtNum t) {
  mjtNum period = clock[0], phase = clock[1];
  if (t < clock[3]) return 0;
  mjtNum k = floor((t - phase) / period + QP_TIME_EPS) + 1.0;
  if (k < clock[2] + 1.0) k = clock[2] + 1.0;
  clock[2] = k;
  clock[3] = phase + k * period - QP_TIME_EPS;
  return 1;
}

/* the captures of the sensors due at the end of this step (see the top of the file) */
static void capture(const mjModel* m, mjData* d, int instance, int n, mjtNum* header) {
  mjtNum* clocks = header + QP_HEADER;
  mjtNum* tactile = clocks + QP_CLOCK * (n + 1);
  mjtNum* vision = tactile + QP_RING * QP_TACTILE_SLOT * n;
  const mjtNum* present = d->plugin_state + m->plugin_stateadr[instance] + n;
  const mjtNum* normal = present + n;
  mjtNum t = d->time;
  double tau[6];
  double w[QP_FLEXURE_SZ_W + 1];
  const double* arg[2];
  double* res[QP_LAW_MAX_OUT] = {tau};
  int i = 0, obj = -1;
  for (int b = 0; b < m->nbody; b++) {
    if (!is_tip(m, b, instance)) continue;
    mjtNum* clock = clocks + QP_CLOCK * i;
    obj = (int)m->body_user[b * m->nuser_body + QP_K_SIZE];
    if (clock_due(clock, t)) {
      mjtNum* slot = tactile + QP_TACTILE_SLOT * (QP_RING * i + (int)clock[4] % QP_RING);
      int j = m->body_jntadr[b];
      slot[0] = t;
      /* the law's outputs: tau, F, T_f0f (row-major), X */
      res[2] = slot + 7;
      res[3] = slot + 1;
      arg[0] = d->qpos + m->jnt_qposadr[j];
      arg[1] = m->body_user + b * m->nuser_body;
      qproll_flexure_law(arg, res, NULL, w, 0);
      for (int k = 0; k < 3; k++) slot[23 + k] = normal[3 * i + k];
      slot[26] = present[i];
      clock[4] += 1.0;
      header[1] += 1.0;
    }
    i++;
  }
  mjtNum* clock = clocks + QP_CLOCK * n;
  if (obj >= 0 && clock_due(clock, t)) {
    mjtNum* slot = vision + QP_VISION_SLOT * ((int)clock[4] % QP_RING);
    slot[0] = t;
    for (int k = 0; k < 3; k++) slot[1 + k] = d->xpos[3 * obj + k];
    for (int k = 0; k < 9; k++) slot[4 + k] = d->xmat[9 * obj + k];
    clock[4] += 1.0;
    header[1] += 1.0;
  }
}

static void advance(const mjModel* m, mjData* d, int instance) {
  int n = n_tips(m, instance);
  mjtNum* slip = d->plugin_state + m->plugin_stateadr[instance];
  mjtNum* present = slip + n;
  mjtNum* normal = slip + 2 * n;
  mjtNum depth[QP_MAX_TIPS];
  for (int i = 0; i < n; i++) {
    present[i] = 0.0;
    depth[i] = mjMAXVAL;
  }
  mjtNum dt = m->opt.timestep;
  for (int c = 0; c < d->ncon; c++) {
    const mjContact* con = d->contact + c;
    int b1 = m->geom_bodyid[con->geom[0]];
    int tip = contact_tip(m, b1, m->geom_bodyid[con->geom[1]], instance);
    if (tip < 0) continue;
    int i = tip_slot(m, tip, instance);
    if (con->dist < depth[i]) {
      /* the contact normal points from geom1 to geom2; nu_f = R_wf^T n, R_wf of this step's
       * kinematics (row-major xmat) */
      mjtNum sign = tip == b1 ? 1.0 : -1.0;
      const mjtNum* R = d->xmat + 9 * tip;
      depth[i] = con->dist;
      present[i] = 1.0;
      for (int k = 0; k < 3; k++) {
        normal[3 * i + k] =
            sign * (R[k] * con->frame[0] + R[3 + k] * con->frame[1] + R[6 + k] * con->frame[2]);
      }
    }
    int a = con->efc_address;
    if (a < 0 || con->dim < 3) continue;
    mjtNum v1 = d->efc_vel[a + 1], v2 = d->efc_vel[a + 2];
    slip[i] += sqrt(v1 * v1 + v2 * v2) * dt;
  }
  mjtNum* header = slip + QP_STATE_PER_TIP * n;
  if (header[0] != 0.0) capture(m, d, instance, n, header);
}

mjPLUGIN_LIB_INIT(qproll_flexure) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = "qproll.flexure";
  plugin.capabilityflags = mjPLUGIN_PASSIVE;
  plugin.nstate = nstate;
  plugin.init = init;
  plugin.reset = reset;
  plugin.compute = compute;
  plugin.advance = advance;
  mjp_registerPlugin(&plugin);
}
