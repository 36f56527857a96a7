/* The simulator's 240 Hz physics step arithmetic in C (issue 15.1): the tyre law on the
 * ray-cast contacts (rollover_gym/sim/tyres.py), the joint forces of the bellows, boom
 * slant, slosh, liquid level, folds and steering (chassis.py, boom.py::_slant_torque) and
 * the slant valve of the active levelling (boom.py::_move_slant_anchor).
 *
 * The Python methods stay the reference implementation: this file mirrors them operation
 * for operation (same order of every sum and product, pow where Python writes **, built
 * with floating-point contraction off), and tests/test_substep_c.py checks that both give
 * the same episodes bit for bit. The PyBullet calls are the same calls with the same
 * arguments, made from here through pybullet's own functions (no Python bytecode between
 * them). The state stays in the simulator's Python lists (loads, lifts, tyre deflections,
 * contact points, normal cache), which the kernel reads and writes in place.
 *
 * Kernel(pb, client_id, robot, wheel_links, spring_joints, boom_centre_link, ground_mask,
 *        diverged_error)                        the PyBullet handles of one episode
 * .configure_tyres(dict)  .configure_springs(dict)  .configure_slant(dict)   constants
 * .tyres(fx_demand | None, loads, lifts, ex, ey, contact_pts, normal_cache, t_s)
 *        -> mean longitudinal contact speed [m/s] of the wheels in contact, or None
 * .springs(slant_anchor, slant_anchor_rate, steer_target_l, steer_target_r) -> joint q list
 * .slant_anchor(roll_ref, anchor) -> (anchor, anchor_rate)
 * .configure_run(dict)  .run(sim, speed_cmd, steer_cmd, boom_cmd, first, count)
 *        the physics steps first .. first + count - 1 of a control period (SprayerSim.step)
 * and two module functions: features_at(pack, x, y) (the terrain features at one point,
 * _features.h) and gate_clearance(...) (the collision gating's geometry, world.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "_features.h"

#define MAX_SURFACES 64
#define MAX_WAVES 256
#define MAX_PATCHES 64
#define N_SPRING 14

typedef struct {
    double long_coeff, corner_coeff, mu, sigma_x, sigma_y, low_damping, low_speed;
} TyreCoeffs;

typedef struct {
    PyObject_HEAD
    PyObject *fn_link_states, *fn_link_state, *fn_rays, *fn_force, *fn_joint_states,
        *fn_joint_control;
    PyObject *args_wheels, *args_boom, *args_wheels_boom, *args_joints, *args_control;
    PyObject *kw_rays, *kw_control, *cid;
    PyObject *robot, *wheel_link[4], *world_frame;
    PyObject *diverged;
    /* tyres */
    int tyres_ok, smooth_normals, n_surfaces;
    double r_wheel, ray_above, ray_below, kt, ct, dt, normal_update_m;
    TyreCoeffs tc[MAX_SURFACES];
    /* the field's analytic surface (terrain.py::Terrain.normal): slopes and waves */
    int n_waves;
    double amp, slope_x, slope_y, waves[MAX_WAVES][3];
    /* ... and its single features (_features.h), packed; NULL: none */
    PyObject *feature_pack;
    long n_features;
    /* surface patches (patches.py): x, y, cos, sin of the heading, half length, half
     * width; the tyre coefficients of patch i are tc[i + 1] */
    int n_patches;
    double patches[MAX_PATCHES][6];
    /* springs */
    int springs_ok, slant_mode, slosh_free;     /* slant: 0 locked, 1 passive, 2 active */
    double preload[4], bell_k, bell_c, stroke, arb, bump_k;
    double roll_k, roll_c, trapeze_c, slant_range, roll_inertia, slant_w, slant_zeta;
    double ms, om_x, om_y, travel_x, travel_y, slosh_zeta, hold_w2, hold_2zw;
    double ml, liquid_target, g, fold_w2, fold_2zw, fold_inertia[4], fold_target[4];
    double steer_inertia, steer_w2, steer_2zw;
    /* the loop of physics steps (run) */
    int run_ok, level_every, active_levelling;
    long n_sub;
    double steer_rate, boom_rate, drive_tau, accel_max, brake_max, drive_kp, drive_ki;
    double drive_force_max, brake_force_max, wheelbase, half_track;
    double boom_drop, boom_pivot_z, boom_arm_l, level_tau;
    PyObject *fn_step, *args_servo, *kw_servo, *args_step;
    /* slant valve */
    int slant_ok;
    double gyro_kp, gyro_kd, slant_rate_max, valve_range, slant_dt;
} Kernel;

/* ---------------------------------------------------------------- helpers */

static int get_double(PyObject *d, const char *key, double *out)
{
    PyObject *v = PyDict_GetItemString(d, key);          /* borrowed */
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "substep kernel: missing constant '%s'", key);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_doubles(PyObject *d, const char *key, double *out, Py_ssize_t n)
{
    PyObject *v = PyDict_GetItemString(d, key), *seq;
    Py_ssize_t i;
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "substep kernel: missing constant '%s'", key);
        return -1;
    }
    seq = PySequence_Fast(v, key);
    if (seq == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "substep kernel: '%s' needs %zd values", key, n);
        Py_DECREF(seq);
        return -1;
    }
    for (i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (out[i] == -1.0 && PyErr_Occurred()) { Py_DECREF(seq); return -1; }
    }
    Py_DECREF(seq);
    return 0;
}

/* item i of a tuple or list as a double */
/* seq[i] as a new reference: PyBullet's results are tuples (and the state lists lists), read
 * without the sequence protocol's dispatch; anything else through it */
static PyObject *get_item(PyObject *seq, Py_ssize_t i)
{
    PyObject *v = NULL;
    if (PyTuple_CheckExact(seq)) {
        if (i >= 0 && i < PyTuple_GET_SIZE(seq)) v = PyTuple_GET_ITEM(seq, i);
    } else if (PyList_CheckExact(seq)) {
        if (i >= 0 && i < PyList_GET_SIZE(seq)) v = PyList_GET_ITEM(seq, i);
    } else {
        return PySequence_GetItem(seq, i);
    }
    if (v == NULL) {
        PyErr_SetString(PyExc_IndexError, "substep kernel: a PyBullet result is too short");
        return NULL;
    }
    Py_INCREF(v);
    return v;
}

static int item_double(PyObject *seq, Py_ssize_t i, double *out)
{
    PyObject *v = get_item(seq, i);
    if (v == NULL) return -1;
    *out = PyFloat_CheckExact(v) ? PyFloat_AS_DOUBLE(v) : PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int item_doubles(PyObject *seq, Py_ssize_t i, double *out, int n)
{
    PyObject *v = get_item(seq, i);
    int k, rc = 0;
    if (v == NULL) return -1;
    for (k = 0; k < n && rc == 0; k++) rc = item_double(v, k, &out[k]);
    Py_DECREF(v);
    return rc;
}

/* list[k] = value (a new float) */
static int set_float(PyObject *list, Py_ssize_t k, double value)
{
    PyObject *f = PyFloat_FromDouble(value);
    if (f == NULL) return -1;
    return PyList_SetItem(list, k, f);                   /* steals f */
}

/* (a, b, c): a new tuple of floats (Py_BuildValue's format parsing costs more than this) */
static PyObject *triple(double a, double b, double c)
{
    PyObject *t = PyTuple_New(3), *x;
    const double v[3] = {a, b, c};
    int i;
    if (t == NULL) return NULL;
    for (i = 0; i < 3; i++) {
        if ((x = PyFloat_FromDouble(v[i])) == NULL) { Py_DECREF(t); return NULL; }
        PyTuple_SET_ITEM(t, i, x);
    }
    return t;
}

/* = min(hi, max(lo, x)) as Python evaluates it (signed zeros included): max keeps lo
 * unless x > lo, min keeps hi unless the other is < hi */
static double clamp(double lo, double hi, double x)
{
    double y = x > lo ? x : lo;
    return y < hi ? y : hi;
}

/* ---------------------------------------------------------------- type */

static void Kernel_dealloc(Kernel *k)
{
    int i;
    Py_XDECREF(k->fn_link_states); Py_XDECREF(k->fn_link_state); Py_XDECREF(k->fn_rays);
    Py_XDECREF(k->fn_force); Py_XDECREF(k->fn_joint_states); Py_XDECREF(k->fn_joint_control);
    Py_XDECREF(k->args_wheels); Py_XDECREF(k->args_boom); Py_XDECREF(k->args_joints);
    Py_XDECREF(k->args_wheels_boom);
    Py_XDECREF(k->args_control); Py_XDECREF(k->kw_rays);
    Py_XDECREF(k->cid); Py_XDECREF(k->kw_control); Py_XDECREF(k->robot);
    for (i = 0; i < 4; i++) Py_XDECREF(k->wheel_link[i]);
    Py_XDECREF(k->world_frame);
    Py_XDECREF(k->diverged); Py_XDECREF(k->fn_step); Py_XDECREF(k->args_servo);
    Py_XDECREF(k->kw_servo); Py_XDECREF(k->args_step); Py_XDECREF(k->feature_pack);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *attr(PyObject *obj, const char *name) { return PyObject_GetAttrString(obj, name); }

static int Kernel_init(Kernel *k, PyObject *args, PyObject *kwds)
{
    PyObject *pb, *cid, *robot, *wheels, *joints, *boom, *mask, *diverged, *torque;
    int i;
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &pb, &cid, &robot, &wheels, &joints, &boom,
                          &mask, &diverged))
        return -1;
    if (!PySequence_Check(wheels) || PySequence_Size(wheels) != 4) {
        PyErr_SetString(PyExc_ValueError, "substep kernel: wheel_links needs 4 links");
        return -1;
    }
    if (!PySequence_Check(joints) || PySequence_Size(joints) != N_SPRING) {
        PyErr_SetString(PyExc_ValueError, "substep kernel: spring_joints needs 14 joints");
        return -1;
    }
    k->fn_link_states = attr(pb, "getLinkStates");
    k->fn_link_state = attr(pb, "getLinkState");
    k->fn_rays = attr(pb, "rayTestBatch");
    k->fn_force = attr(pb, "applyExternalForce");
    k->fn_joint_states = attr(pb, "getJointStates");
    k->fn_joint_control = attr(pb, "setJointMotorControlArray");
    k->world_frame = attr(pb, "WORLD_FRAME");
    torque = attr(pb, "TORQUE_CONTROL");
    if (!k->fn_link_states || !k->fn_link_state || !k->fn_rays || !k->fn_force
        || !k->fn_joint_states || !k->fn_joint_control || !k->world_frame || !torque) {
        Py_XDECREF(torque);
        return -1;
    }
    Py_INCREF(robot); k->robot = robot;
    for (i = 0; i < 4; i++)
        if ((k->wheel_link[i] = get_item(wheels, i)) == NULL) { Py_DECREF(torque); return -1; }
    /* positional arguments, the client last (pybullet's keyword parsing costs ~0.1-0.3 us a
     * call): getLinkState(s)(body, link(s), computeLinkVelocity=1, computeForwardKinematics=0,
     * physicsClientId), getJointStates(body, joints, physicsClientId) */
    Py_INCREF(cid); Py_XSETREF(k->cid, cid);
    k->args_wheels = Py_BuildValue("(OOiiO)", robot, wheels, 1, 0, cid);
    k->args_boom = Py_BuildValue("(OOiiO)", robot, boom, 1, 0, cid);
    {   /* the four wheels and the boom centre in one getLinkStates (run: levelling) */
        PyObject *both = PySequence_List(wheels);
        if (both == NULL || PyList_Append(both, boom)) { Py_XDECREF(both); Py_DECREF(torque); return -1; }
        k->args_wheels_boom = Py_BuildValue("(OOiiO)", robot, both, 1, 0, cid);
        Py_DECREF(both);
    }
    k->args_joints = Py_BuildValue("(OOO)", robot, joints, cid);
    k->args_control = Py_BuildValue("(OOO)", robot, joints, torque);
    Py_DECREF(torque);
    k->kw_rays = Py_BuildValue("{s:O,s:O}", "collisionFilterMask", mask, "physicsClientId", cid);
    k->kw_control = Py_BuildValue("{s:O,s:O}", "forces", Py_None, "physicsClientId", cid);
    if (!k->args_wheels || !k->args_boom || !k->args_wheels_boom || !k->args_joints || !k->args_control
        || !k->kw_rays || !k->kw_control)
        return -1;
    Py_INCREF(diverged); k->diverged = diverged;
    return 0;
}

/* ---------------------------------------------------------------- configuration */

static PyObject *configure_tyres(Kernel *k, PyObject *d)
{
    PyObject *coeffs, *seq;
    Py_ssize_t i, n;
    double smooth;
    if (!PyDict_Check(d)) { PyErr_SetString(PyExc_TypeError, "configure_tyres needs a dict"); return NULL; }
    if (get_double(d, "r_wheel", &k->r_wheel) || get_double(d, "ray_above", &k->ray_above)
        || get_double(d, "ray_below", &k->ray_below) || get_double(d, "kt", &k->kt)
        || get_double(d, "ct", &k->ct) || get_double(d, "dt", &k->dt)
        || get_double(d, "normal_update_m", &k->normal_update_m)
        || get_double(d, "smooth_normals", &smooth))
        return NULL;
    k->smooth_normals = smooth != 0.0;
    coeffs = PyDict_GetItemString(d, "coefficients");
    if (coeffs == NULL) { PyErr_SetString(PyExc_KeyError, "substep kernel: missing 'coefficients'"); return NULL; }
    seq = PySequence_Fast(coeffs, "coefficients");
    if (seq == NULL) return NULL;
    n = PySequence_Fast_GET_SIZE(seq);
    if (n < 1 || n > MAX_SURFACES) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "substep kernel: 1 to %d tyre surfaces", MAX_SURFACES);
        return NULL;
    }
    for (i = 0; i < n; i++) {
        double c[7];
        if (item_doubles(seq, i, c, 7)) { Py_DECREF(seq); return NULL; }
        k->tc[i] = (TyreCoeffs){c[0], c[1], c[2], c[3], c[4], c[5], c[6]};
    }
    Py_DECREF(seq);
    k->n_surfaces = (int)n;
    if (get_double(d, "amp", &k->amp) || get_double(d, "slope_x", &k->slope_x)
        || get_double(d, "slope_y", &k->slope_y))
        return NULL;
    coeffs = PyDict_GetItemString(d, "waves");
    if (coeffs == NULL) { PyErr_SetString(PyExc_KeyError, "substep kernel: missing 'waves'"); return NULL; }
    seq = PySequence_Fast(coeffs, "waves");
    if (seq == NULL) return NULL;
    n = PySequence_Fast_GET_SIZE(seq);
    if (n > MAX_WAVES) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "substep kernel: at most %d terrain waves", MAX_WAVES);
        return NULL;
    }
    for (i = 0; i < n; i++)
        if (item_doubles(seq, i, k->waves[i], 3)) { Py_DECREF(seq); return NULL; }
    Py_DECREF(seq);
    k->n_waves = (int)n;
    coeffs = PyDict_GetItemString(d, "features");        /* optional: bytes (pack_features) */
    if (coeffs != NULL && coeffs != Py_None) {
        if (!PyBytes_Check(coeffs)
            || PyBytes_GET_SIZE(coeffs) % (FEATURE_DOUBLES * (Py_ssize_t)sizeof(double))) {
            PyErr_SetString(PyExc_TypeError, "substep kernel: 'features' must be the bytes of "
                            "features.pack_features");
            return NULL;
        }
        Py_INCREF(coeffs);
        Py_XSETREF(k->feature_pack, coeffs);
        k->n_features = (long)(PyBytes_GET_SIZE(coeffs) / (FEATURE_DOUBLES * sizeof(double)));
    } else {
        Py_CLEAR(k->feature_pack);
        k->n_features = 0;
    }
    coeffs = PyDict_GetItemString(d, "patches");
    if (coeffs == NULL) { PyErr_SetString(PyExc_KeyError, "substep kernel: missing 'patches'"); return NULL; }
    seq = PySequence_Fast(coeffs, "patches");
    if (seq == NULL) return NULL;
    n = PySequence_Fast_GET_SIZE(seq);
    if (n > MAX_PATCHES || n + 1 > k->n_surfaces) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "substep kernel: at most %d patches, each with its "
                     "coefficients", MAX_PATCHES);
        return NULL;
    }
    for (i = 0; i < n; i++)
        if (item_doubles(seq, i, k->patches[i], 6)) { Py_DECREF(seq); return NULL; }
    Py_DECREF(seq);
    k->n_patches = (int)n;
    k->tyres_ok = 1;
    Py_RETURN_NONE;
}

static PyObject *configure_springs(Kernel *k, PyObject *d)
{
    double mode, free_;
    if (!PyDict_Check(d)) { PyErr_SetString(PyExc_TypeError, "configure_springs needs a dict"); return NULL; }
    if (get_doubles(d, "preload", k->preload, 4) || get_double(d, "bell_k", &k->bell_k)
        || get_double(d, "bell_c", &k->bell_c) || get_double(d, "stroke", &k->stroke)
        || get_double(d, "arb", &k->arb) || get_double(d, "bump_k", &k->bump_k)
        || get_double(d, "slant_mode", &mode) || get_double(d, "roll_k", &k->roll_k)
        || get_double(d, "roll_c", &k->roll_c) || get_double(d, "trapeze_c", &k->trapeze_c)
        || get_double(d, "slant_range", &k->slant_range)
        || get_double(d, "roll_inertia", &k->roll_inertia)
        || get_double(d, "slant_w", &k->slant_w) || get_double(d, "slant_zeta", &k->slant_zeta)
        || get_double(d, "ms", &k->ms) || get_double(d, "slosh_free", &free_)
        || get_double(d, "om_x", &k->om_x) || get_double(d, "om_y", &k->om_y)
        || get_double(d, "travel_x", &k->travel_x) || get_double(d, "travel_y", &k->travel_y)
        || get_double(d, "slosh_zeta", &k->slosh_zeta) || get_double(d, "hold_w2", &k->hold_w2)
        || get_double(d, "hold_2zw", &k->hold_2zw) || get_double(d, "ml", &k->ml)
        || get_double(d, "liquid_target", &k->liquid_target) || get_double(d, "g", &k->g)
        || get_double(d, "fold_w2", &k->fold_w2) || get_double(d, "fold_2zw", &k->fold_2zw)
        || get_doubles(d, "fold_inertia", k->fold_inertia, 4)
        || get_doubles(d, "fold_target", k->fold_target, 4)
        || get_double(d, "steer_inertia", &k->steer_inertia)
        || get_double(d, "steer_w2", &k->steer_w2) || get_double(d, "steer_2zw", &k->steer_2zw))
        return NULL;
    if (mode != 0.0 && mode != 1.0 && mode != 2.0) {
        PyErr_SetString(PyExc_ValueError, "substep kernel: slant_mode is 0, 1 or 2");
        return NULL;
    }
    k->slant_mode = (int)mode;
    k->slosh_free = free_ != 0.0;
    k->springs_ok = 1;
    Py_RETURN_NONE;
}

static PyObject *configure_slant(Kernel *k, PyObject *d)
{
    if (!PyDict_Check(d)) { PyErr_SetString(PyExc_TypeError, "configure_slant needs a dict"); return NULL; }
    if (get_double(d, "gyro_kp", &k->gyro_kp) || get_double(d, "gyro_kd", &k->gyro_kd)
        || get_double(d, "rate_max", &k->slant_rate_max)
        || get_double(d, "range", &k->valve_range) || get_double(d, "dt", &k->slant_dt))
        return NULL;
    k->slant_ok = 1;
    Py_RETURN_NONE;
}

static PyObject *configure_run(Kernel *k, PyObject *d)
{
    PyObject *pb, *joints, *servo, *cid, *mode, *kw;
    double every, active, n_sub;
    if (!PyDict_Check(d)) { PyErr_SetString(PyExc_TypeError, "configure_run needs a dict"); return NULL; }
    if (get_double(d, "steer_rate", &k->steer_rate) || get_double(d, "boom_rate", &k->boom_rate)
        || get_double(d, "drive_tau", &k->drive_tau) || get_double(d, "accel_max", &k->accel_max)
        || get_double(d, "brake_max", &k->brake_max) || get_double(d, "drive_kp", &k->drive_kp)
        || get_double(d, "drive_ki", &k->drive_ki)
        || get_double(d, "drive_force_max", &k->drive_force_max)
        || get_double(d, "brake_force_max", &k->brake_force_max)
        || get_double(d, "wheelbase", &k->wheelbase) || get_double(d, "half_track", &k->half_track)
        || get_double(d, "boom_drop", &k->boom_drop) || get_double(d, "boom_pivot_z", &k->boom_pivot_z)
        || get_double(d, "boom_arm_l", &k->boom_arm_l) || get_double(d, "level_tau", &k->level_tau)
        || get_double(d, "level_every", &every) || get_double(d, "active_levelling", &active)
        || get_double(d, "n_sub", &n_sub))
        return NULL;
    k->n_sub = (long)n_sub;
    k->level_every = (int)every;
    k->active_levelling = active != 0.0;
    pb = PyDict_GetItemString(d, "pb");
    joints = PyDict_GetItemString(d, "boom_joints");
    servo = PyDict_GetItemString(d, "boom_servo");
    cid = PyDict_GetItemString(d, "client_id");
    if (!pb || !joints || !servo || !cid || !PyDict_Check(servo)) {
        PyErr_SetString(PyExc_KeyError, "configure_run: pb, boom_joints, boom_servo, client_id");
        return NULL;
    }
    mode = PyObject_GetAttrString(pb, "POSITION_CONTROL");
    if (mode == NULL) return NULL;
    Py_XSETREF(k->args_servo, Py_BuildValue("(OOO)", k->robot, joints, mode));
    Py_DECREF(mode);
    kw = PyDict_Copy(servo);
    if (kw == NULL || PyDict_SetItemString(kw, "physicsClientId", cid)) { Py_XDECREF(kw); return NULL; }
    Py_XSETREF(k->kw_servo, kw);
    Py_XSETREF(k->fn_step, PyObject_GetAttrString(pb, "stepSimulation"));
    Py_XSETREF(k->args_step, PyTuple_Pack(1, cid));   /* stepSimulation(physicsClientId) */
    if (!k->args_servo || !k->fn_step || !k->args_step) return NULL;
    k->run_ok = 1;
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- tyres (tyres.py) */

/* (T1) radial_force */
static double radial_force(double k_npm, double c_nspm, double comp, double rate)
{
    double f;
    if (comp <= 0.0) return 0.0;
    f = k_npm * comp + c_nspm * rate;
    return f > 0.0 ? f : 0.0;
}

/* (T2)-(T5) horizontal_forces; fz > 0 here. parked: fx_demand is None */
static void horizontal_forces(const TyreCoeffs *tc, double fz, double vx, double vy,
                              int parked, double fx_demand, double *ex, double *ey, double dt,
                              double *fx_out, double *fy_out)
{
    double avx = vx >= 0.0 ? vx : -vx, low, fx, fy, fmax, ftot;
    double e_y = (*ey + vy * dt) / (1.0 + avx * dt / tc->sigma_y);          /* (T2) */
    double e_x;
    low = 1.0 - avx / tc->low_speed;
    low = low > 0.0 ? low * tc->low_damping : 0.0;
    fy = -fz * (tc->corner_coeff * e_y / tc->sigma_y + low * vy);            /* (T3) */
    if (parked) {                                                            /* (T4) */
        e_x = (*ex + vx * dt) / (1.0 + avx * dt / tc->sigma_x);
        fx = -fz * (tc->long_coeff * e_x / tc->sigma_x + low * vx);
    } else {
        fx = fx_demand;
        e_x = 0.0;
    }
    fmax = tc->mu * fz;                                                      /* (T5) */
    ftot = sqrt(fx * fx + fy * fy);
    if (ftot > fmax) {
        double s = fmax / ftot;
        fx *= s; fy *= s; e_x *= s; e_y *= s;
    }
    *fx_out = fx; *fy_out = fy; *ex = e_x; *ey = e_y;
}

static int zero_wheel(PyObject *loads, PyObject *lifts, PyObject *ex_l, PyObject *ey_l,
                      int k, double lift)
{
    return (set_float(loads, k, 0.0) || set_float(lifts, k, lift) || set_float(ex_l, k, 0.0)
            || set_float(ey_l, k, 0.0)) ? -1 : 0;
}

/* = Terrain.normal: the unit normal of the sum of waves and the features at (x, y) */
static void wave_normal(const Kernel *k, double x, double y, double n[3])
{
    double gx = k->slope_x, gy = k->slope_y, inv;
    int i;
    if (k->amp != 0.0) {
        for (i = 0; i < k->n_waves; i++) {
            double kx = k->waves[i][0], ky = k->waves[i][1], ph = k->waves[i][2];
            double c = k->amp * cos(kx * x + ky * y + ph);
            gx += c * kx;
            gy += c * ky;
        }
    }
    if (k->n_features > 0) {
        double f[3];
        features_at((const double *)PyBytes_AS_STRING(k->feature_pack), k->n_features, x, y, f);
        gx = gx + f[1];
        gy = gy + f[2];
    }
    inv = 1.0 / sqrt(gx * gx + gy * gy + 1.0);
    n[0] = -gx * inv; n[1] = -gy * inv; n[2] = inv;
}

/* the contact normal: the held analytic normal (field) or the facet normal of the hit */
static int contact_normal(Kernel *k, PyObject *cache, int w, PyObject *hit, double n[3])
{
    double hxy[3], c[2];
    PyObject *entry, *fresh;
    if (!k->smooth_normals) return item_doubles(hit, 4, n, 3);
    if (item_doubles(hit, 3, hxy, 3)) return -1;
    entry = PyList_GetItem(cache, w);                    /* borrowed */
    if (entry == NULL || item_double(entry, 0, &c[0]) || item_double(entry, 1, &c[1])) return -1;
    if (pow(hxy[0] - c[0], 2.0) + pow(hxy[1] - c[1], 2.0) > pow(k->normal_update_m, 2.0)) {
        wave_normal(k, hxy[0], hxy[1], n);
        fresh = Py_BuildValue("(dd(ddd))", hxy[0], hxy[1], n[0], n[1], n[2]);
        return (fresh == NULL || PyList_SetItem(cache, w, fresh)) ? -1 : 0;
    }
    return item_doubles(entry, 2, n, 3);
}

/* = patches.py::surface_index_at: the coefficients under the hit point (the last patch
 * that contains it, else the terrain's own) */
static const TyreCoeffs *surface_at(Kernel *k, PyObject *hit)
{
    double p[3];
    int i;
    if (item_doubles(hit, 3, p, 3)) return NULL;
    for (i = k->n_patches - 1; i >= 0; i--) {
        const double *q = k->patches[i];
        double dx = p[0] - q[0], dy = p[1] - q[1];
        if (fabs(q[2] * dx + q[3] * dy) <= q[4] && fabs(-q[3] * dx + q[2] * dy) <= q[5])
            return &k->tc[i + 1];
    }
    return &k->tc[0];
}

/* = TyreMixin._cast_wheel_rays + _apply_tyre_forces: the forces applied; returns the mean
 * longitudinal contact speed (a float) or None (no wheel in contact), NULL on error */
static PyObject *do_tyres(Kernel *k, int parked, double fx_demand, PyObject *loads,
                          PyObject *lifts, PyObject *ex_l, PyObject *ey_l, PyObject *pts,
                          PyObject *cache, double t_s, PyObject *link_states)
{
    PyObject *st = NULL, *hits = NULL, *starts = NULL, *ends = NULL, *ray_args = NULL;
    PyObject *result = NULL;
    double axes[4][6], pos[4][3], vel[4][3], ang[4][3];
    double a, b, ray_len, v_sum = 0.0;
    int w, n_contact = 0;
    const TyreCoeffs *tc = &k->tc[0];
    if (link_states != NULL) { Py_INCREF(link_states); st = link_states; }  /* (run's fetch) */
    else st = PyObject_Call(k->fn_link_states, k->args_wheels, NULL);
    if (st == NULL) return NULL;
    starts = PyList_New(4); ends = PyList_New(4);
    if (starts == NULL || ends == NULL) goto done;
    a = k->ray_above; b = k->r_wheel + k->ray_below;
    for (w = 0; w < 4; w++) {
        PyObject *s = get_item(st, w);
        double q[4], *p = pos[w];
        int bad;
        if (s == NULL) goto done;
        bad = item_doubles(s, 0, p, 3) || item_doubles(s, 1, q, 4) || item_doubles(s, 6, vel[w], 3)
              || item_doubles(s, 7, ang[w], 3);
        Py_DECREF(s);
        if (bad) goto done;
        {
            double qx = q[0], qy = q[1], qz = q[2], qw = q[3];
            double zx = 2 * (qx * qz + qy * qw), zy = 2 * (qy * qz - qx * qw);
            double zz = 1 - 2 * (qx * qx + qy * qy);
            double xx = 1 - 2 * (qy * qy + qz * qz), xy = 2 * (qx * qy + qz * qw);
            double xz = 2 * (qx * qz - qy * qw);
            double *ax = axes[w];
            ax[0] = xx; ax[1] = xy; ax[2] = xz; ax[3] = zx; ax[4] = zy; ax[5] = zz;
            PyList_SET_ITEM(starts, w, triple(p[0] + a * zx, p[1] + a * zy, p[2] + a * zz));
            PyList_SET_ITEM(ends, w, triple(p[0] - b * zx, p[1] - b * zy, p[2] - b * zz));
            if (!PyList_GET_ITEM(starts, w) || !PyList_GET_ITEM(ends, w)) goto done;
        }
    }
    ray_args = PyTuple_Pack(2, starts, ends);
    if (ray_args == NULL) goto done;
    hits = PyObject_Call(k->fn_rays, ray_args, k->kw_rays);
    if (hits == NULL) goto done;
    ray_len = k->ray_above + k->r_wheel + k->ray_below;
    for (w = 0; w < 4; w++) {
        PyObject *hit = get_item(hits, w), *obj, *force, *pc, *call, *ret;
        double frac, n[3], cosang, d_perp, comp, fz, rx, ry, rz, cvx, cvy, cvz, xn;
        double hx, hy, hz, inv, lx, ly, lz, v_long, v_lat, fx, fy, ex, ey, f3[3];
        double *ax = axes[w], *p = pos[w], *v = vel[w], *om = ang[w];
        long body;
        if (hit == NULL) goto done;
        obj = get_item(hit, 0);
        body = obj ? PyLong_AsLong(obj) : -1;
        Py_XDECREF(obj);
        if (PyErr_Occurred()) { Py_DECREF(hit); goto done; }
        if (body < 0) {
            Py_DECREF(hit);
            if (zero_wheel(loads, lifts, ex_l, ey_l, w, k->ray_below)) goto done;
            continue;
        }
        if (k->n_patches > 0 && (tc = surface_at(k, hit)) == NULL) { Py_DECREF(hit); goto done; }
        if (contact_normal(k, cache, w, hit, n) || item_double(hit, 2, &frac)) { Py_DECREF(hit); goto done; }
        Py_DECREF(hit);
        cosang = ax[3] * n[0] + ax[4] * n[1] + ax[5] * n[2];
        d_perp = (frac * ray_len - k->ray_above) * (cosang > 1e-3 ? cosang : 1e-3);
        comp = k->r_wheel - d_perp;
        if (comp <= 0.0) {
            if (zero_wheel(loads, lifts, ex_l, ey_l, w, -comp)) goto done;
            continue;
        }
        if (set_float(lifts, w, 0.0)) goto done;
        fz = radial_force(k->kt, k->ct, comp, -(v[0] * n[0] + v[1] * n[1] + v[2] * n[2]));
        if (set_float(loads, w, fz)) goto done;
        if (fz <= 0.0) {
            if (set_float(ex_l, w, 0.0) || set_float(ey_l, w, 0.0)) goto done;
            continue;
        }
        rx = -d_perp * n[0]; ry = -d_perp * n[1]; rz = -d_perp * n[2];
        cvx = v[0] + om[1] * rz - om[2] * ry;
        cvy = v[1] + om[2] * rx - om[0] * rz;
        cvz = v[2] + om[0] * ry - om[1] * rx;
        xn = ax[0] * n[0] + ax[1] * n[1] + ax[2] * n[2];
        hx = ax[0] - xn * n[0]; hy = ax[1] - xn * n[1]; hz = ax[2] - xn * n[2];
        inv = 1.0 / sqrt(hx * hx + hy * hy + hz * hz);
        hx = hx * inv; hy = hy * inv; hz = hz * inv;
        lx = n[1] * hz - n[2] * hy; ly = n[2] * hx - n[0] * hz; lz = n[0] * hy - n[1] * hx;
        v_long = cvx * hx + cvy * hy + cvz * hz;
        v_lat = cvx * lx + cvy * ly + cvz * lz;
        v_sum += v_long;
        n_contact += 1;
        if (item_double(ex_l, w, &ex) || item_double(ey_l, w, &ey)) goto done;
        horizontal_forces(tc, fz, v_long, v_lat, parked, fx_demand, &ex, &ey, k->dt, &fx, &fy);
        if (set_float(ex_l, w, ex) || set_float(ey_l, w, ey)) goto done;
        f3[0] = fz * n[0] + fx * hx + fy * lx;
        f3[1] = fz * n[1] + fx * hy + fy * ly;
        f3[2] = fz * n[2] + fx * hz + fy * lz;
        if (!(isfinite(f3[0]) && isfinite(f3[1]) && isfinite(f3[2]))) {
            char buf[64];
            PyOS_snprintf(buf, sizeof buf, "%.3f", t_s);
            PyErr_Format(k->diverged, "non-finite tyre force at t = %s s", buf);
            goto done;
        }
        force = triple(f3[0], f3[1], f3[2]);
        pc = triple(p[0] + rx, p[1] + ry, p[2] + rz);
        if (force == NULL || pc == NULL) { Py_XDECREF(force); Py_XDECREF(pc); goto done; }
        Py_INCREF(pc);
        if (PyList_SetItem(pts, w, pc)) { Py_DECREF(force); Py_DECREF(pc); goto done; }
        call = PyTuple_Pack(6, k->robot, k->wheel_link[w], force, pc, k->world_frame, k->cid);
        Py_DECREF(force); Py_DECREF(pc);
        if (call == NULL) goto done;
        ret = PyObject_Call(k->fn_force, call, NULL);
        Py_DECREF(call);
        if (ret == NULL) goto done;
        Py_DECREF(ret);
    }
    if (n_contact) result = PyFloat_FromDouble(v_sum / n_contact);
    else { Py_INCREF(Py_None); result = Py_None; }
done:
    Py_XDECREF(st); Py_XDECREF(hits); Py_XDECREF(starts); Py_XDECREF(ends); Py_XDECREF(ray_args);
    return result;
}

static int check_lists(PyObject *const *lists, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!PyList_Check(lists[i])) {
            PyErr_SetString(PyExc_TypeError, "substep kernel: the wheel states are lists");
            return -1;
        }
    return 0;
}

/* tyres(fx_demand | None, loads, lifts, ex, ey, contact_pts, normal_cache, t_s) */
static PyObject *tyres(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    double t_s, fx_demand = 0.0;
    int parked;
    if (nargs != 8) { PyErr_SetString(PyExc_TypeError, "tyres() takes 8 arguments"); return NULL; }
    if (!k->tyres_ok) { PyErr_SetString(PyExc_RuntimeError, "configure_tyres first"); return NULL; }
    t_s = PyFloat_AsDouble(args[7]);
    if (t_s == -1.0 && PyErr_Occurred()) return NULL;
    parked = args[0] == Py_None;
    if (!parked && (fx_demand = PyFloat_AsDouble(args[0])) == -1.0 && PyErr_Occurred()) return NULL;
    if (check_lists(args + 1, 6)) return NULL;
    return do_tyres(k, parked, fx_demand, args[1], args[2], args[3], args[4], args[5], args[6], t_s,
                    NULL);
}

/* ---------------------------------------------------------------- springs (chassis.py) */

/* = BoomMixin._slant_torque */
static double slant_torque(Kernel *k, double q, double qd, double anchor, double anchor_rate)
{
    double tau, over;
    if (k->slant_mode == 0) return -k->roll_k * q - k->roll_c * qd;
    if (k->slant_mode == 2) {
        double w = k->slant_w;
        tau = -k->roll_inertia * (w * w * (q - anchor) + 2.0 * k->slant_zeta * w
                                  * (qd - anchor_rate));
    } else {
        tau = -k->trapeze_c * qd;
    }
    over = fabs(q) - k->slant_range;
    if (over > 0.0) tau -= k->roll_k * copysign(over, q);
    return tau;
}

/* the joint positions as a list (SprayerSim._spring_q) */
static PyObject *float_list(const double *v, int n)
{
    PyObject *list = PyList_New(n), *f;
    int i;
    if (list == NULL) return NULL;
    for (i = 0; i < n; i++) {
        if ((f = PyFloat_FromDouble(v[i])) == NULL) { Py_DECREF(list); return NULL; }
        PyList_SET_ITEM(list, i, f);
    }
    return list;
}

/* = ChassisMixin._spring_forces: the torques applied; the joint positions into q (0, -1 on
 * error) */
static int do_springs(Kernel *k, double anchor, double anchor_rate, double tl, double tr,
                      double q[N_SPRING])
{
    double qd[N_SPRING], tau[N_SPRING], extra[4];
    double d_front, d_rear, ms = k->ms;
    PyObject *js, *tlist = NULL, *ret;
    int i, n = 0;
    js = PyObject_Call(k->fn_joint_states, k->args_joints, NULL);
    if (js == NULL) return -1;
    for (i = 0; i < N_SPRING; i++) {
        PyObject *s = get_item(js, i);
        int bad = s == NULL || item_double(s, 0, &q[i]) || item_double(s, 1, &qd[i]);
        Py_XDECREF(s);
        if (bad) { Py_DECREF(js); return -1; }
    }
    Py_DECREF(js);
    d_front = k->arb * (q[0] - q[1]);
    d_rear = k->arb * (q[2] - q[3]);
    extra[0] = d_front; extra[1] = -d_front; extra[2] = d_rear; extra[3] = -d_rear;
    for (i = 0; i < 4; i++) {
        double f = k->preload[i] + k->bell_k * q[i] + k->bell_c * qd[i] + extra[i];
        double over = fabs(q[i]) - k->stroke;
        if (over > 0.0) f += k->bump_k * over * (q[i] > 0 ? 1.0 : -1.0);
        tau[n++] = -f;
    }
    tau[n++] = slant_torque(k, q[4], qd[4], anchor, anchor_rate);
    if (k->slosh_free) {
        double zeta = k->slosh_zeta, om_[2] = {k->om_x, k->om_y}, tr_[2] = {k->travel_x, k->travel_y};
        for (i = 5; i <= 6; i++) {
            double om = om_[i - 5], travel = tr_[i - 5];
            double f = -ms * om * om * q[i] - 2.0 * zeta * ms * om * qd[i];
            double over = fabs(q[i]) - travel;
            if (over > 0.0) f -= ms * (k->hold_w2 * copysign(over, q[i]) + k->hold_2zw * qd[i]);
            tau[n++] = f;
        }
    } else {
        for (i = 5; i <= 6; i++) tau[n++] = -ms * k->hold_w2 * q[i] - ms * k->hold_2zw * qd[i];
    }
    tau[n++] = k->ml * (k->g - k->hold_w2 * (q[7] - k->liquid_target) - k->hold_2zw * qd[7]);
    for (i = 0; i < 4; i++)
        tau[n++] = -k->fold_inertia[i] * (k->fold_w2 * (q[8 + i] - k->fold_target[i])
                                         + k->fold_2zw * qd[8 + i]);
    tau[n++] = -k->steer_inertia * (k->steer_w2 * (q[12] - tl) + k->steer_2zw * qd[12]);
    tau[n++] = -k->steer_inertia * (k->steer_w2 * (q[13] - tr) + k->steer_2zw * qd[13]);
    if ((tlist = float_list(tau, N_SPRING)) == NULL) return -1;
    if (PyDict_SetItemString(k->kw_control, "forces", tlist)) { Py_DECREF(tlist); return -1; }
    ret = PyObject_Call(k->fn_joint_control, k->args_control, k->kw_control);
    PyDict_SetItemString(k->kw_control, "forces", Py_None);
    Py_DECREF(tlist);
    if (ret == NULL) return -1;
    Py_DECREF(ret);
    return 0;
}

/* springs(slant_anchor, slant_anchor_rate, steer_target_l, steer_target_r) */
static PyObject *springs(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    double anchor, anchor_rate, tl, tr;
    if (nargs != 4) { PyErr_SetString(PyExc_TypeError, "springs() takes 4 arguments"); return NULL; }
    if (!k->springs_ok) { PyErr_SetString(PyExc_RuntimeError, "configure_springs first"); return NULL; }
    anchor = PyFloat_AsDouble(args[0]); anchor_rate = PyFloat_AsDouble(args[1]);
    tl = PyFloat_AsDouble(args[2]); tr = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred()) return NULL;
    {
        double q[N_SPRING];
        if (do_springs(k, anchor, anchor_rate, tl, tr, q)) return NULL;
        return float_list(q, N_SPRING);
    }
}

/* = frames.rotmat: the rotation matrix (row-major) of an (x, y, z, w) quaternion */
static void quat_to_matrix(const double q[4], double M[9])
{
    double x = q[0], y = q[1], z = q[2], w = q[3];
    M[0] = 1 - 2 * (y * y + z * z); M[1] = 2 * (x * y - z * w); M[2] = 2 * (x * z + y * w);
    M[3] = 2 * (x * y + z * w); M[4] = 1 - 2 * (x * x + z * z); M[5] = 2 * (y * z - x * w);
    M[6] = 2 * (x * z - y * w); M[7] = 2 * (y * z + x * w); M[8] = 1 - 2 * (x * x + y * y);
}

/* ---------------------------------------------------------------- slant valve (boom.py) */

/* = BoomMixin._move_slant_anchor: the new anchor and its rate */
static int do_slant(Kernel *k, double ref, double anchor, double *q0_out, double *rate_out,
                    PyObject *boom_state)
{
    PyObject *st;
    double q[4], w[3], phi_b, rate_b, rate, q0, r_max, lim;
    double R00, R10, R20, R21, R22;
    if (boom_state != NULL) { Py_INCREF(boom_state); st = boom_state; }   /* (run's fetch) */
    else st = PyObject_Call(k->fn_link_state, k->args_boom, NULL);
    if (st == NULL) return -1;
    if (item_doubles(st, 5, q, 4) || item_doubles(st, 7, w, 3)) { Py_DECREF(st); return -1; }
    Py_DECREF(st);
    {   /* frames.rotmat's entries */
        double x = q[0], y = q[1], z = q[2], qw = q[3];
        R00 = 1 - 2 * (y * y + z * z);
        R10 = 2 * (x * y + z * qw);
        R20 = 2 * (x * z - y * qw);
        R21 = 2 * (y * z + x * qw);
        R22 = 1 - 2 * (x * x + y * y);
    }
    phi_b = atan2(R21, R22);
    rate_b = w[0] * R00 + w[1] * R10 + w[2] * R20;
    r_max = k->slant_rate_max; lim = k->valve_range;
    rate = -k->gyro_kp * (phi_b - ref) - k->gyro_kd * rate_b;
    rate = clamp(-r_max, r_max, rate);
    q0 = clamp(-lim, lim, anchor + rate * k->slant_dt);
    *q0_out = q0;
    *rate_out = (q0 - anchor) / k->slant_dt;
    return 0;
}

/* slant_anchor(roll_ref, anchor) -> (anchor, anchor_rate) */
static PyObject *slant_anchor(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    double ref, anchor, q0, rate;
    if (nargs != 2) { PyErr_SetString(PyExc_TypeError, "slant_anchor() takes 2 arguments"); return NULL; }
    if (!k->slant_ok) { PyErr_SetString(PyExc_RuntimeError, "configure_slant first"); return NULL; }
    ref = PyFloat_AsDouble(args[0]); anchor = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred()) return NULL;
    if (do_slant(k, ref, anchor, &q0, &rate, NULL)) return NULL;
    return Py_BuildValue("(dd)", q0, rate);
}

/* ---------------------------------------------------------------- the loop (simulator.py) */

/* the simulator's state the loop reads and writes (attribute name, value) */
enum { S_STEER, S_BOOM, S_DRIVE_REF, S_WHEEL_SPEED, S_DRIVE_INT, S_T, S_LAST_STEER, S_LAST_BOOM,
       S_ROLL_DESIRED, S_ROLL_REF, S_ANCHOR, S_ANCHOR_RATE, S_N_RW,
       S_LATERAL = S_N_RW, S_MASS, S_DRIVE_HOLD, S_N };
static const char *STATE_NAMES[S_N] = {
    "steer_rad", "boom_height_m", "drive_ref_mps", "_wheel_speed_mps", "_drive_int", "t_s",
    "_last_steer", "_last_boom", "_boom_roll_desired", "_boom_roll_ref", "_slant_anchor",
    "_slant_anchor_rate", "lateral_force_n", "total_mass_kg", "_drive_hold_int"};

typedef struct {
    double x[S_N], tl, tr;
    long level_count;
} RunState;

static int get_attr_double(PyObject *o, const char *name, double *out)
{
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int set_attr_double(PyObject *o, const char *name, double value)
{
    PyObject *v = PyFloat_FromDouble(value);
    int rc;
    if (v == NULL) return -1;
    rc = PyObject_SetAttrString(o, name, v);
    Py_DECREF(v);
    return rc;
}

static int read_state(PyObject *sim, RunState *st)
{
    PyObject *v;
    int i;
    for (i = 0; i < S_N; i++)
        if (get_attr_double(sim, STATE_NAMES[i], &st->x[i])) return -1;
    v = PyObject_GetAttrString(sim, "_steer_targets");
    if (v == NULL) return -1;
    i = item_double(v, 0, &st->tl) || item_double(v, 1, &st->tr);
    Py_DECREF(v);
    if (i) return -1;
    v = PyObject_GetAttrString(sim, "_level_count");
    if (v == NULL) return -1;
    st->level_count = PyLong_AsLong(v);
    Py_DECREF(v);
    return (st->level_count == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int write_state(PyObject *sim, const RunState *st)
{
    PyObject *v;
    int i, rc;
    for (i = 0; i < S_N_RW; i++)
        if (set_attr_double(sim, STATE_NAMES[i], st->x[i])) return -1;
    v = Py_BuildValue("(dd)", st->tl, st->tr);
    if (v == NULL) return -1;
    rc = PyObject_SetAttrString(sim, "_steer_targets", v);
    Py_DECREF(v);
    if (rc) return -1;
    v = PyLong_FromLong(st->level_count);
    if (v == NULL) return -1;
    rc = PyObject_SetAttrString(sim, "_level_count", v);
    Py_DECREF(v);
    return rc;
}

/* = ChassisMixin._actuators with _actuate_positions */
static int actuators(Kernel *k, RunState *st, double speed_cmd, double steer_cmd, double boom_cmd)
{
    double *x = st->x, dt = k->dt, ds, db, acc, lim;
    int speeding_up;
    ds = k->steer_rate * dt;
    x[S_STEER] += clamp(-ds, ds, steer_cmd - x[S_STEER]);
    db = k->boom_rate * dt;
    x[S_BOOM] += clamp(-db, db, boom_cmd - x[S_BOOM]);
    acc = (speed_cmd - x[S_DRIVE_REF]) / k->drive_tau;
    speeding_up = x[S_DRIVE_REF] * acc >= 0.0;
    lim = speeding_up ? k->accel_max : k->brake_max;
    acc = clamp(-lim, lim, acc);
    x[S_DRIVE_REF] += acc * dt;
    if (fabs(x[S_DRIVE_REF] - speed_cmd) < 1e-3) x[S_DRIVE_REF] = speed_cmd;
    if (x[S_STEER] != x[S_LAST_STEER]) {          /* MachineParams.ackermann_angles_rad */
        double steer = x[S_STEER], L = k->wheelbase, r;
        x[S_LAST_STEER] = steer;
        if (fabs(steer) < 1e-9) {
            st->tl = 0.0; st->tr = 0.0;
        } else {
            r = L / tan(steer);
            st->tl = atan(L / (r - k->half_track));
            st->tr = atan(L / (r + k->half_track));
        }
    }
    if (x[S_BOOM] != x[S_LAST_BOOM]) {            /* MachineParams.boom_arm_angle_rad */
        double th;
        PyObject *targets, *ret;
        x[S_LAST_BOOM] = x[S_BOOM];
        th = asin((x[S_BOOM] + k->boom_drop - k->boom_pivot_z) / k->boom_arm_l);
        targets = Py_BuildValue("[dd]", th, -th);
        if (targets == NULL || PyDict_SetItemString(k->kw_servo, "targetPositions", targets)) {
            Py_XDECREF(targets);
            return -1;
        }
        Py_DECREF(targets);
        ret = PyObject_Call(k->fn_joint_control, k->args_servo, k->kw_servo);
        if (ret == NULL) return -1;
        Py_DECREF(ret);
    }
    return 0;
}

/* = ChassisMixin._drive_force_per_wheel: 1 and the force, or 0 when parked (rims held) */
static int drive_force(Kernel *k, RunState *st, double *f_out)
{
    double *x = st->x, v = x[S_WHEEL_SPEED], e, f, lim_hi, lim_lo;
    if (x[S_DRIVE_REF] == 0.0 && fabs(v) < 0.3) {
        x[S_DRIVE_INT] = x[S_DRIVE_HOLD];           /* hill hold: chassis.hill_hold_integral */
        return 0;
    }
    e = x[S_DRIVE_REF] - v;
    f = x[S_MASS] * (k->drive_kp * e + k->drive_ki * x[S_DRIVE_INT]);
    lim_hi = v >= 0 ? k->drive_force_max : k->brake_force_max;
    lim_lo = v >= 0 ? -k->brake_force_max : -k->drive_force_max;
    if (lim_lo < f && f < lim_hi) x[S_DRIVE_INT] += e * k->dt;
    *f_out = clamp(lim_lo, lim_hi, f) / 4.0;
    return 1;
}

static double ltr(double a, double b)               /* truth.py::ltr */
{
    double s = a + b;
    return s > 1e-6 ? (a - b) / s : 0.0;
}

static int list_doubles(PyObject *list, double *out, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyList_GET_ITEM(list, i));
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* one physics step of the loop: SprayerSim._substep with its LTR trace (not the base read);
 * link_states: the wheels' (and the boom's) states fetched by run, or NULL */
static int physics_step(Kernel *k, PyObject *sim, RunState *st, PyObject *const *lists,
                        double speed_cmd, double steer_cmd, double boom_cmd, double *q_last,
                        int *have_q, PyObject *link_states)
{
    double *x = st->x, fx = 0.0;
    int driven;
    PyObject *v, *ret;
    if (actuators(k, st, speed_cmd, steer_cmd, boom_cmd)) return -1;
    driven = drive_force(k, st, &fx);
    v = do_tyres(k, !driven, fx, lists[0], lists[1], lists[2], lists[3], lists[4], lists[5],
                 x[S_T], link_states);
    if (v == NULL) return -1;
    if (v != Py_None) x[S_WHEEL_SPEED] = PyFloat_AsDouble(v);
    Py_DECREF(v);
    {
        double q[N_SPRING];
        if (do_springs(k, x[S_ANCHOR], x[S_ANCHOR_RATE], st->tl, st->tr, q)) return -1;
        memcpy(q_last, q, sizeof q);
        *have_q = 1;
    }
    if (x[S_LATERAL] != 0.0) {
        ret = PyObject_CallMethod(sim, "_push_chassis", "d", x[S_LATERAL]);
        if (ret == NULL) return -1;
        Py_DECREF(ret);
    }
    ret = PyObject_Call(k->fn_step, k->args_step, NULL);
    if (ret == NULL) return -1;
    Py_DECREF(ret);
    return 0;
}

/* = BoomMixin._level_boom (the sensor sample is the Python _sample_levelling); boom_state:
 * the boom centre's link state after this physics step (NULL: fetched here) */
static int level_boom(Kernel *k, PyObject *sim, RunState *st, PyObject *boom_state)
{
    double *x = st->x;
    st->level_count += 1;
    if (st->level_count >= k->level_every) {
        PyObject *ret;
        st->level_count = 0;
        if (write_state(sim, st)) return -1;
        ret = PyObject_CallMethod(sim, "_sample_levelling", NULL);
        if (ret == NULL) return -1;
        Py_DECREF(ret);
        if (get_attr_double(sim, "_boom_roll_desired", &x[S_ROLL_DESIRED])) return -1;
    }
    if (k->active_levelling) {
        x[S_ROLL_REF] += (x[S_ROLL_DESIRED] - x[S_ROLL_REF]) * k->dt / k->level_tau;
        return do_slant(k, x[S_ROLL_REF], x[S_ANCHOR], &x[S_ANCHOR], &x[S_ANCHOR_RATE],
                        boom_state);
    }
    return 0;
}

static int trace_buffer(PyObject *sim, const char *name, Py_buffer *buf, long last)
{
    PyObject *a = PyObject_GetAttrString(sim, name);
    int rc;
    if (a == NULL) return -1;
    rc = PyObject_GetBuffer(a, buf, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT);
    Py_DECREF(a);
    if (rc) return -1;
    if (buf->itemsize != 8 || strcmp(buf->format, "d") != 0 || buf->len / 8 <= last) {
        PyBuffer_Release(buf);
        PyErr_Format(PyExc_ValueError, "substep kernel: %s must be float64 of length > %ld",
                     name, last);
        return -1;
    }
    return 0;
}

/* run(sim, speed_cmd, steer_cmd, boom_cmd, first, count): the physics steps first ..
 * first + count - 1 of a control period (SprayerSim._run_substeps); at the period's last
 * one the base is read in Python (SprayerSim._after_substep: TruthMixin._read_base) */
static PyObject *run(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *LIST_NAMES[6] = {"_loads", "_lifts", "_ex", "_ey", "_contact_pts",
                                        "_normal_cache"};
    PyObject *sim, *lists[6] = {0}, *q_list = NULL, *idx, *result = NULL, *states = NULL;
    double speed_cmd, steer_cmd, boom_cmd, fz[4], q_last[N_SPRING];
    long first, count, i;
    RunState st;
    Py_buffer la = {0}, lo = {0};
    int n, ok = 0, bufs = 0, have_q = 0, defer = k->active_levelling;
    if (nargs != 6) { PyErr_SetString(PyExc_TypeError, "run() takes 6 arguments"); return NULL; }
    if (!k->tyres_ok || !k->springs_ok || !k->slant_ok || !k->run_ok) {
        PyErr_SetString(PyExc_RuntimeError, "substep kernel: configure it first");
        return NULL;
    }
    sim = args[0];
    speed_cmd = PyFloat_AsDouble(args[1]); steer_cmd = PyFloat_AsDouble(args[2]);
    boom_cmd = PyFloat_AsDouble(args[3]);
    first = PyLong_AsLong(args[4]); count = PyLong_AsLong(args[5]);
    if (PyErr_Occurred()) return NULL;
    if (first < 0 || count < 0) { PyErr_SetString(PyExc_ValueError, "run(): first, count >= 0"); return NULL; }
    for (n = 0; n < 6; n++)
        if ((lists[n] = PyObject_GetAttrString(sim, LIST_NAMES[n])) == NULL) goto done;
    if (check_lists(lists, 6)) goto done;
    for (n = 0; n < 6; n++)
        if (PyList_GET_SIZE(lists[n]) != 4) {
            PyErr_SetString(PyExc_ValueError, "substep kernel: four wheels per state list");
            goto done;
        }
    if (read_state(sim, &st)) goto done;
    if (trace_buffer(sim, "substep_ltr_la", &la, first + count - 1)) goto done;
    bufs = 1;
    if (trace_buffer(sim, "substep_ltr_lo", &lo, first + count - 1)) goto done;
    bufs = 2;
    for (i = first; i < first + count; i++) {
        /* Active levelling reads the boom centre's state after each physics step. Nothing
         * moves the bodies between that read and the next step's read of the wheels, so one
         * getLinkStates serves both: the step before's levelling runs here, on the boom's
         * entry, before this step's actuators (the order of every other call unchanged) */
        if (defer) {
            Py_XSETREF(states, PyObject_Call(k->fn_link_states, k->args_wheels_boom, NULL));
            if (states == NULL) goto fail;
            if (i > first) {
                PyObject *boom = get_item(states, 4);
                int bad = boom == NULL || level_boom(k, sim, &st, boom);
                Py_XDECREF(boom);
                if (bad) goto fail;
                st.x[S_T] += k->dt;
            }
        }
        if (physics_step(k, sim, &st, lists, speed_cmd, steer_cmd, boom_cmd, q_last, &have_q,
                         states))
            goto fail;
        if (list_doubles(lists[0], fz, 4)) goto fail;
        ((double *)la.buf)[i] = ltr(fz[0] + fz[2], fz[1] + fz[3]);
        ((double *)lo.buf)[i] = ltr(fz[0] + fz[1], fz[2] + fz[3]);
        if (i == k->n_sub - 1) {        /* the period's end: the base for the truth and IMU */
            PyObject *ret;
            if (write_state(sim, &st)) goto fail;
            ret = PyObject_CallMethod(sim, "_read_base", "O", Py_True);
            if (ret == NULL) goto fail;
            Py_DECREF(ret);
        }
        if (!defer || i == first + count - 1) {       /* (the call's last: nothing follows) */
            if (level_boom(k, sim, &st, NULL)) goto fail;
            st.x[S_T] += k->dt;
        }
    }
    ok = 1;
fail:   /* the state reached so far goes back to the simulator either way (the error kept) */
    {
        PyObject *et = NULL, *ev = NULL, *etb = NULL;
        int back;
        if (!ok) PyErr_Fetch(&et, &ev, &etb);
        back = write_state(sim, &st) == 0;
        if (back && have_q) {       /* the last completed physics step's joint positions */
            q_list = float_list(q_last, N_SPRING);
            back = q_list != NULL && PyObject_SetAttrString(sim, "_spring_q", q_list) == 0;
        }
        if (back && count > 0) {
            idx = PyLong_FromLong(first + count - 1);
            back = idx != NULL && PyObject_SetAttrString(sim, "_sub_i", idx) == 0;
            Py_XDECREF(idx);
        }
        if (!ok) PyErr_Restore(et, ev, etb);      /* the loop's error wins over a later one */
        else if (back) { Py_INCREF(Py_None); result = Py_None; }
    }
done:
    if (bufs > 0) PyBuffer_Release(&la);
    if (bufs > 1) PyBuffer_Release(&lo);
    for (n = 0; n < 6; n++) Py_XDECREF(lists[n]);
    Py_XDECREF(q_list);
    Py_XDECREF(states);
    return result;
}

/* ---------------------------------------------------------------- module */

static PyMethodDef Kernel_methods[] = {
    {"configure_tyres", (PyCFunction)configure_tyres, METH_O, "the tyre constants (a dict)"},
    {"configure_springs", (PyCFunction)configure_springs, METH_O, "the joint-force constants"},
    {"configure_slant", (PyCFunction)configure_slant, METH_O, "the slant valve's constants"},
    {"configure_run", (PyCFunction)configure_run, METH_O, "the actuators' and drive's constants"},
    {"run", (PyCFunction)(void (*)(void))run, METH_FASTCALL,
     "run(sim, speed_cmd, steer_cmd, boom_cmd, first, count): physics steps first.. of a period"},
    {"tyres", (PyCFunction)(void (*)(void))tyres, METH_FASTCALL,
     "ray-cast contacts and tyre forces of the four wheels (applied)"},
    {"springs", (PyCFunction)(void (*)(void))springs, METH_FASTCALL,
     "joint forces of the bellows, slant, slosh, liquid, folds and steering (applied)"},
    {"slant_anchor", (PyCFunction)(void (*)(void))slant_anchor, METH_FASTCALL,
     "the active levelling's valve: (anchor, anchor rate)"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rollover_gym.sim._substep.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The physics step's arithmetic of one SprayerSim episode (see the module).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Kernel_init,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_methods = Kernel_methods,
};

/* features_at(pack, x, y) -> (z, dz/dx, dz/dy): features.py's scalar path */
static PyObject *py_features_at(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    double x, y, out[3];
    Py_ssize_t size;
    (void)mod;
    if (nargs != 3 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "features_at(pack: bytes, x: float, y: float)");
        return NULL;
    }
    size = PyBytes_GET_SIZE(args[0]);
    if (size % (FEATURE_DOUBLES * (Py_ssize_t)sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "features_at: pack is not whole features");
        return NULL;
    }
    x = PyFloat_AsDouble(args[1]);
    if (x == -1.0 && PyErr_Occurred()) return NULL;
    y = PyFloat_AsDouble(args[2]);
    if (y == -1.0 && PyErr_Occurred()) return NULL;
    features_at((const double *)PyBytes_AS_STRING(args[0]),
                (long)(size / (FEATURE_DOUBLES * (Py_ssize_t)sizeof(double))), x, y, out);
    return Py_BuildValue("(ddd)", out[0], out[1], out[2]);
}

/* = the geometry of world.py::_update_collision_gating (its numpy form is the reference):
 * gate_clearance(points, counts, origin, R, link_states, grid, x0, res, n) -> tuple of the
 * smallest sample clearance above the heightfield's bilinear height per collision body.
 * points: (N, 3) float64 sample points (buffer), counts: points per body (the chassis
 * first, in the base frame origin + R, R row-major 9 floats), link_states: getLinkStates
 * (world position [4], quaternion [5]) of the other bodies; grid: (n * n) float64 heights,
 * flat [i n + j] with i along x, from x0 every res (Terrain.height_fast_m). The frame
 * products are written out (numpy's matmul sums them in its own order: agreement ~1e-15,
 * and the gating compares the clearance with a 0.25 m threshold). */
static PyObject *py_gate_clearance(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer pts = {0}, grid = {0};
    PyObject *counts, *states, *out = NULL;
    double origin[3], R[9], x0, res, hi;
    long n, n_body, b, i, first = 0;
    (void)mod;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "gate_clearance(points, counts, origin, R, "
                        "link_states, grid, x0, res, n)");
        return NULL;
    }
    counts = args[1]; states = args[4];
    if (PyObject_GetBuffer(args[0], &pts, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(args[5], &grid, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) goto done;
    if (pts.itemsize != 8 || grid.itemsize != 8 || pts.len % 24) {
        PyErr_SetString(PyExc_TypeError, "gate_clearance: points (N, 3) and grid of float64");
        goto done;
    }
    for (i = 0; i < 3; i++) if (item_double(args[2], i, &origin[i])) goto done;
    for (i = 0; i < 9; i++) if (item_double(args[3], i, &R[i])) goto done;
    x0 = PyFloat_AsDouble(args[6]);
    res = PyFloat_AsDouble(args[7]);
    n = PyLong_AsLong(args[8]);
    if (PyErr_Occurred()) goto done;
    n_body = (long)PySequence_Size(counts);
    if (n_body < 1 || PySequence_Size(states) != n_body - 1 || n < 2
        || grid.len / 8 != (Py_ssize_t)n * n) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "gate_clearance: counts, link_states and the "
                            "grid do not match");
        goto done;
    }
    out = PyTuple_New(n_body);
    if (out == NULL) goto done;
    hi = n - 1.000001;
    for (b = 0; b < n_body; b++) {
        double o[3], M[9], best = INFINITY;
        long count;
        PyObject *c = get_item(counts, b);
        if (c == NULL) { Py_CLEAR(out); goto done; }
        count = PyLong_AsLong(c);
        Py_DECREF(c);
        if ((count == -1 && PyErr_Occurred()) || count < 1
            || (first + count) * 24 > pts.len) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "gate_clearance: counts");
            Py_CLEAR(out); goto done;
        }
        if (b == 0) {
            memcpy(o, origin, sizeof o); memcpy(M, R, sizeof M);
        } else {
            PyObject *st = get_item(states, b - 1);
            double q[4];
            int bad = st == NULL || item_doubles(st, 4, o, 3) || item_doubles(st, 5, q, 4);
            Py_XDECREF(st);
            if (bad) { Py_CLEAR(out); goto done; }
            quat_to_matrix(q, M);
        }
        for (i = first; i < first + count; i++) {
            const double *sp = (const double *)pts.buf + 3 * i;
            double x = M[0] * sp[0] + M[1] * sp[1] + M[2] * sp[2] + o[0];
            double y = M[3] * sp[0] + M[4] * sp[1] + M[5] * sp[2] + o[1];
            double z = M[6] * sp[0] + M[7] * sp[1] + M[8] * sp[2] + o[2];
            double fx = f_clip((x - x0) / res, 0.0, hi), fy = f_clip((y - x0) / res, 0.0, hi);
            double u, v, h, gap;
            const double *zz = (const double *)grid.buf;
            long gi, gj, k;
            if (!(fx == fx) || !(fy == fy)) { best = NAN; continue; }   /* (before the casts) */
            gi = (long)fx; gj = (long)fy;
            u = fx - gi; v = fy - gj;
            k = gi * n + gj;
            h = ((1 - u) * (1 - v) * zz[k] + u * (1 - v) * zz[k + n]
                 + (1 - u) * v * zz[k + 1] + u * v * zz[k + n + 1]);
            gap = z - h;
            if (!(gap >= best) && best == best) best = gap;       /* NaN sticks */
        }
        first += count;
        PyTuple_SET_ITEM(out, b, PyFloat_FromDouble(best));
    }
done:
    if (pts.obj) PyBuffer_Release(&pts);
    if (grid.obj) PyBuffer_Release(&grid);
    return out;
}

static PyMethodDef module_methods[] = {
    {"gate_clearance", (PyCFunction)(void (*)(void))py_gate_clearance, METH_FASTCALL,
     "the collision gating's smallest clearance per body (see world.py)"},
    {"features_at", (PyCFunction)(void (*)(void))py_features_at, METH_FASTCALL,
     "features_at(pack, x, y) -> (z, dz/dx, dz/dy) of the packed terrain features"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_substep",
                                    "The simulator's physics-step arithmetic in C.", -1,
                                    module_methods};

PyMODINIT_FUNC PyInit__substep(void)
{
    PyObject *m;
    if (PyType_Ready(&KernelType) < 0) return NULL;
    m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
