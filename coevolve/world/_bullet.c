/* One episode's per-step work through Bullet's C client API: the compiled episode loop.

The Python loop of coevolve/world/episode.py makes five pybullet calls a step, and pybullet turns
each answer into Python tuples (16 links x 8 tuples for the walker's link states) that the loop
then takes apart again. Here the same work is done on the answers themselves: this module calls
the b3* functions that the pinned pybullet module exports, on the very client pybullet opened,
with the commands pybullet's own wrapper (examples/pybullet/pybullet.c of Bullet 3.2.7) sends for

    setJointMotorControlArray(body, active, TORQUE_CONTROL, forces=...)
    stepSimulation()
    getLinkStates(body, all links, computeLinkVelocity=1, computeForwardKinematics=1)
    getJointStates(body, active)       <- read from the link states' answer, see observe()
    getContactPoints(body, plane)

in that order, and computes the observation, the fall test and the reward operation for
operation as episode.py does: IEEE doubles, no contraction into fused multiply-adds
(-ffp-contract=off), no built-in replacements of libm calls (-fno-builtin), and glibc's libm,
which CPython's math module calls too. math.hypot is CPython's own algorithm, not libm's, so it
is called through the C API. Both loops therefore compute the same bits; tests/test_world.py
compares them on every robot, observation by observation.

The client: pybullet keeps its clients' handles in a table, `sPhysicsClients1`, that it does not
export; bind() finds it in the module's symbol table (.symtab) and checks its type and size.
Built by setup.py where a C compiler is present; without one, coevolve runs the Python loop.
*/

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <dlfcn.h>
#include <elf.h>
#include <fcntl.h>
#include <math.h>
#include <string.h>
#include <unistd.h>

#ifndef SOURCE_DIGEST /* setup.py defines it: the SHA-256 of this file, to catch a stale build */
#define SOURCE_DIGEST ""
#endif

/* ---- Bullet's C client API (PhysicsClientC_API.h, SharedMemoryPublic.h of Bullet 3.2.7, zlib
   licence): the handles, the structs read back and the constants this module uses. */
typedef struct b3Client_ *Client;
typedef struct b3Command_ *Command;
typedef struct b3Status_ *Status;

struct b3JointInfo {
    char m_linkName[1024];
    char m_jointName[1024];
    int m_jointType, m_qIndex, m_uIndex, m_jointIndex, m_flags;
    double m_jointDamping, m_jointFriction, m_jointLowerLimit, m_jointUpperLimit;
    double m_jointMaxForce, m_jointMaxVelocity;
    double m_parentFrame[7], m_childFrame[7], m_jointAxis[3];
    int m_parentIndex, m_qSize, m_uSize;
};

struct b3ContactPointData {
    int m_contactFlags, m_bodyUniqueIdA, m_bodyUniqueIdB, m_linkIndexA, m_linkIndexB;
    double m_positionOnAInWS[3], m_positionOnBInWS[3], m_contactNormalOnBInWS[3];
    double m_contactDistance, m_normalForce;
    double m_linearFrictionForce1, m_linearFrictionForce2;
    double m_linearFrictionDirection1[3], m_linearFrictionDirection2[3];
};

struct b3ContactInformation {
    int m_numContactPoints;
    struct b3ContactPointData *m_contactPointData;
};

enum {
    CONTROL_MODE_TORQUE = 1,
    CMD_ACTUAL_STATE_UPDATE_COMPLETED = 21,
    CMD_CONTACT_POINT_INFORMATION_COMPLETED = 39,
    MAX_PHYSICS_CLIENTS = 1024, /* pybullet.c */
    MAX_LINKS = 128,            /* Bullet's MAX_DEGREE_OF_FREEDOM: no body has more */
};

static struct {
    int (*can_submit)(Client);
    Status (*submit)(Client, Command);
    int (*status_type)(Status);
    Command (*step)(Client);
    Command (*torques)(Client, int, int);
    int (*set_torque)(Command, int, double);
    int (*joint_info)(Client, int, int, struct b3JointInfo *);
    int (*num_joints)(Client, int);
    Command (*state)(Client, int);
    int (*state_velocities)(Command, int);
    int (*state_kinematics)(Command, int);
    int (*actual_state)(Status, int *, int *, int *, int *, const double **, const double **,
                        const double **, const double **, const double **, const double **,
                        const double **, const double **);
    Command (*contacts)(Client);
    void (*contacts_of_a)(Command, int);
    void (*contacts_of_b)(Command, int);
    void (*contact_points)(Client, struct b3ContactInformation *);
} b3;

static const char *const B3_NAMES[] = {
    "b3CanSubmitCommand", "b3SubmitClientCommandAndWaitStatus", "b3GetStatusType",
    "b3InitStepSimulationCommand", "b3JointControlCommandInit2",
    "b3JointControlSetDesiredForceTorque", "b3GetJointInfo", "b3GetNumJoints",
    "b3RequestActualStateCommandInit", "b3RequestActualStateCommandComputeLinkVelocity",
    "b3RequestActualStateCommandComputeForwardKinematics", "b3GetStatusActualState2",
    "b3InitRequestContactPointInformation", "b3SetContactFilterBodyA",
    "b3SetContactFilterBodyB", "b3GetContactPointInformation",
};
#define N_B3 (sizeof(B3_NAMES) / sizeof(B3_NAMES[0]))

static Client *clients;     /* pybullet's sPhysicsClients1, once bound */
static PyObject *BulletError; /* a Bullet command that failed */

/* ------------------------------------------------------------------------------- binding */

/* st_value of the .symtab symbols `names` in the ELF file at `path` (0 where absent), after
   checking that the first is an object of `size` bytes. 0 on success, else an error set. */
static int symbol_values(const char *path, const char *const *names, int n, Elf64_Addr *values,
                         Elf64_Xword size) {
    int fd = open(path, O_RDONLY), result = -1;
    Elf64_Ehdr eh;
    Elf64_Shdr *sections = NULL;
    Elf64_Sym *symbols = NULL;
    char *strings = NULL;
    memset(values, 0, n * sizeof(*values));
    if (fd < 0) {
        PyErr_SetFromErrnoWithFilename(PyExc_OSError, path);
        return -1;
    }
    if (pread(fd, &eh, sizeof eh, 0) != sizeof eh || memcmp(eh.e_ident, ELFMAG, SELFMAG) != 0 ||
        eh.e_ident[EI_CLASS] != ELFCLASS64 || eh.e_shentsize != sizeof(Elf64_Shdr)) {
        PyErr_Format(PyExc_ImportError, "%s is not a 64-bit ELF file", path);
        goto done;
    }
    sections = PyMem_Malloc(eh.e_shnum * sizeof(Elf64_Shdr));
    if (!sections || pread(fd, sections, eh.e_shnum * sizeof(Elf64_Shdr), eh.e_shoff) !=
                         (ssize_t)(eh.e_shnum * sizeof(Elf64_Shdr))) {
        PyErr_Format(PyExc_ImportError, "cannot read the sections of %s", path);
        goto done;
    }
    for (int s = 0; s < eh.e_shnum; s++) {
        Elf64_Shdr *sym = &sections[s], *str;
        if (sym->sh_type != SHT_SYMTAB || sym->sh_link >= eh.e_shnum) continue;
        str = &sections[sym->sh_link];
        symbols = PyMem_Malloc(sym->sh_size);
        strings = PyMem_Malloc(str->sh_size + 1);
        if (!symbols || !strings ||
            pread(fd, symbols, sym->sh_size, sym->sh_offset) != (ssize_t)sym->sh_size ||
            pread(fd, strings, str->sh_size, str->sh_offset) != (ssize_t)str->sh_size) {
            PyErr_Format(PyExc_ImportError, "cannot read the symbol table of %s", path);
            goto done;
        }
        strings[str->sh_size] = '\0';
        for (size_t i = 0; i < sym->sh_size / sizeof(Elf64_Sym); i++) {
            if (symbols[i].st_name >= str->sh_size) continue;
            for (int k = 0; k < n; k++) {
                if (strcmp(strings + symbols[i].st_name, names[k]) != 0) continue;
                if (k == 0 && (ELF64_ST_TYPE(symbols[i].st_info) != STT_OBJECT ||
                               symbols[i].st_size != size))
                    continue;
                values[k] = symbols[i].st_value;
            }
        }
        break;
    }
    for (int k = 0; k < n; k++) {
        if (values[k] == 0) {
            PyErr_Format(PyExc_ImportError, "%s has no symbol %s%s", path, names[k],
                         k == 0 ? " of the expected type and size (a stripped or other build)"
                                : "");
            goto done;
        }
    }
    result = 0;
done:
    PyMem_Free(strings);
    PyMem_Free(symbols);
    PyMem_Free(sections);
    close(fd);
    return result;
}

static PyObject *bind(PyObject *self, PyObject *arg) {
    const char *path = PyUnicode_AsUTF8(arg);
    void *lib, **slots = (void **)&b3;
    const char *names[2] = {"sPhysicsClients1", B3_NAMES[0]};
    Elf64_Addr values[2];
    if (!path) return NULL;
    if (clients) Py_RETURN_NONE;
    lib = dlopen(path, RTLD_NOW | RTLD_NOLOAD); /* the module already loaded, not a second copy */
    if (!lib) return PyErr_Format(PyExc_ImportError, "pybullet is not loaded from %s", path);
    for (size_t i = 0; i < N_B3; i++) {
        slots[i] = dlsym(lib, B3_NAMES[i]);
        if (!slots[i]) return PyErr_Format(PyExc_ImportError, "%s does not export %s", path,
                                           B3_NAMES[i]);
    }
    if (symbol_values(path, names, 2, values, MAX_PHYSICS_CLIENTS * sizeof(Client)) < 0)
        return NULL;
    /* the load address: where an exported function is, less its value in the file */
    clients = (Client *)((char *)slots[0] - values[1] + values[0]);
    Py_RETURN_NONE;
}

static Client client_of(int id) {
    Client c = (clients && id >= 0 && id < MAX_PHYSICS_CLIENTS) ? clients[id] : NULL;
    if (!c || !b3.can_submit(c)) {
        PyErr_Format(BulletError, "pybullet client %d is not connected", id);
        return NULL;
    }
    return c;
}

static PyObject *num_joints(PyObject *self, PyObject *args) {
    int id, body;
    Client c;
    if (!PyArg_ParseTuple(args, "ii", &id, &body) || !(c = client_of(id))) return NULL;
    return PyLong_FromLong(b3.num_joints(c, body));
}

/* -------------------------------------------------------------------------------- episode */

typedef struct {
    PyObject_HEAD
    Client client;
    int body, plane, n_act, n_links, torso, n_contact, n_fall, elements, null_torque;
    int energy_from_output, steps, steps_cap, n_obs;
    int active[MAX_LINKS], q_index[MAX_LINKS], u_index[MAX_LINKS], contact[MAX_LINKS];
    int fall[MAX_LINKS];
    double mid[MAX_LINKS], inv_half[MAX_LINKS], scale[MAX_LINKS];
    double min_height, max_pitch, dt, target, speed_limit, speed_coef, body_limit;
    double limit_penalty, floor_penalty, energy_coef;
    PyObject *hypot;
    /* the episode so far */
    double z0, potential, total;
    double flags[MAX_LINKS];     /* the previous step's contacts: the observation lags */
    char touching[MAX_LINKS];    /* links touching the plane at the previous step */
    char tested[MAX_LINKS];      /* `touching` as the last fall test saw it (why it ended) */
    double position[MAX_LINKS];  /* the clipped normalised joint positions last observed */
    double effort[MAX_LINKS];    /* |torque| (or |output|·scale) of the last action */
    /* the last observation's parts the reward and the fall test read */
    double mx, my, z, pitch, joint_excess;
    int at_limit;
    double speed[MAX_LINKS]; /* of each contact link (elements only), last observed */
} Episode;

static int int_list(PyObject *seq, int *out, int *n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    Py_ssize_t len = PySequence_Fast_GET_SIZE(fast);
    if (len > MAX_LINKS) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "%s: %zd values, at most %d", what, len, MAX_LINKS);
        return -1;
    }
    for (Py_ssize_t i = 0; i < len; i++) {
        out[i] = (int)PyLong_AsLong(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    *n = (int)len;
    Py_DECREF(fast);
    return 0;
}

static int float_list(PyObject *seq, double *out, int n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "%s: expected %d values", what, n);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int Episode_init(Episode *e, PyObject *args, PyObject *kw) {
    static char *names[] = {
        "client", "body", "plane", "active", "n_links", "torso", "contact", "fall",
        "elements", "mid", "inv_half", "scale", "null_torque", "energy_from_output",
        "min_height", "max_pitch", "dt", "target", "speed_limit", "speed_coef", "body_limit",
        "limit_penalty", "floor_penalty", "energy_coef", "steps_cap", "hypot", NULL};
    PyObject *active, *contact, *fall, *mid, *inv_half, *scale, *hypot;
    int id;
    struct b3JointInfo info;
    if (!PyArg_ParseTupleAndKeywords(
            args, kw, "iiiOiiOOpOOOppddddddddddiO", names, &id, &e->body, &e->plane, &active,
            &e->n_links, &e->torso, &contact, &fall, &e->elements, &mid, &inv_half, &scale,
            &e->null_torque, &e->energy_from_output, &e->min_height, &e->max_pitch, &e->dt,
            &e->target, &e->speed_limit, &e->speed_coef, &e->body_limit, &e->limit_penalty,
            &e->floor_penalty, &e->energy_coef, &e->steps_cap, &hypot))
        return -1;
    if (int_list(active, e->active, &e->n_act, "active joints") < 0 ||
        int_list(contact, e->contact, &e->n_contact, "contact links") < 0 ||
        int_list(fall, e->fall, &e->n_fall, "fall links") < 0 ||
        float_list(mid, e->mid, e->n_act, "mid") < 0 ||
        float_list(inv_half, e->inv_half, e->n_act, "inv_half") < 0 ||
        float_list(scale, e->scale, e->n_act, "scale") < 0)
        return -1;
    if (e->n_links > MAX_LINKS || e->torso < 0 || e->torso >= e->n_links) {
        PyErr_Format(PyExc_ValueError, "%d links, torso %d", e->n_links, e->torso);
        return -1;
    }
    for (int i = 0; i < e->n_contact; i++)
        if (e->contact[i] < 0 || e->contact[i] >= e->n_links) {
            PyErr_Format(PyExc_ValueError, "contact link %d out of range", e->contact[i]);
            return -1;
        }
    if (!(e->client = client_of(id))) return -1;
    if (b3.num_joints(e->client, e->body) != e->n_links) {
        PyErr_Format(PyExc_ValueError, "body %d has %d joints, not %d", e->body,
                     b3.num_joints(e->client, e->body), e->n_links);
        return -1;
    }
    for (int i = 0; i < e->n_act; i++) { /* what the wrapper looks up for each torque */
        if (!b3.joint_info(e->client, e->body, e->active[i], &info)) {
            PyErr_Format(PyExc_ValueError, "no joint %d", e->active[i]);
            return -1;
        }
        e->q_index[i] = info.m_qIndex;
        e->u_index[i] = info.m_uIndex;
    }
    Py_INCREF(hypot);
    Py_XSETREF(e->hypot, hypot);
    e->n_obs = 8 + 2 * e->n_act + e->n_contact;
    e->steps = 0;
    e->total = e->z0 = e->potential = 0.0;
    memset(e->flags, 0, sizeof e->flags);
    memset(e->touching, 0, sizeof e->touching);
    memset(e->tested, 0, sizeof e->tested);
    memset(e->effort, 0, sizeof e->effort);
    return 0;
}

static void Episode_dealloc(Episode *e) {
    Py_XDECREF(e->hypot);
    Py_TYPE(e)->tp_free((PyObject *)e);
}

/* -hypot(target - mx, my) / dt, with CPython's hypot: NAN and an error set when it fails */
static double potential(Episode *e) {
    PyObject *xy[2] = {PyFloat_FromDouble(e->target - e->mx), PyFloat_FromDouble(e->my)};
    PyObject *h = (xy[0] && xy[1]) ? PyObject_Vectorcall(e->hypot, xy, 2, NULL) : NULL;
    double out = h ? -PyFloat_AsDouble(h) / e->dt : NAN;
    Py_XDECREF(xy[0]);
    Py_XDECREF(xy[1]);
    Py_XDECREF(h);
    return out;
}

static double clip(double v) { return v > 5.0 ? 5.0 : v < -5.0 ? -5.0 : v; } /* OBS_CLIP */

/* The state read of one observation (getLinkStates' command) and the observation itself:
   unclipped values summed into *sum (the finite test), clipped ones written to obs. 0, or -1
   with an error set. */
static int observe(Episode *e, double *obs, int first, double *sum) {
    Client c = e->client;
    Command cmd;
    Status st;
    const double *q_all, *u_all, *links, *velocities, *q, *v;
    int body, n_links, n_q, n_u; /* as b3GetStatusActualState2 reports them */
    double sx = 0.0, sy = 0.0;
    double values[8 + 3 * MAX_LINKS];
    int n = 0;

    cmd = b3.state(c, e->body);
    b3.state_velocities(cmd, 1);
    b3.state_kinematics(cmd, 1);
    st = b3.submit(c, cmd);
    if (b3.status_type(st) != CMD_ACTUAL_STATE_UPDATE_COMPLETED ||
        !b3.actual_state(st, &body, &n_links, &n_q, &n_u, NULL, &q_all, &u_all, NULL, NULL, NULL,
                         &links, &velocities) ||
        n_links != e->n_links) {
        PyErr_SetString(BulletError, "getLinkState failed.");
        return -1;
    }
    /* the arrays b3GetLinkState copies from: per link, the centre of mass' position and
       orientation (7 values) and its linear then angular velocity (6) */
    for (int l = 0; l < n_links; l++) {
        sx += links[7 * l];
        sy += links[7 * l + 1];
    }
    q = links + 7 * e->torso + 3;
    v = velocities + 6 * e->torso;
    for (int i = 0; e->elements && i < e->n_contact; i++) { /* read before the next command */
        const double *u = velocities + 6 * e->contact[i];
        e->speed[i] = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    }
    e->z = links[7 * e->torso + 2];
    e->mx = sx / e->n_links;
    e->my = sy / e->n_links;
    {
        double qx = q[0], qy = q[1], qz = q[2], qw = q[3];
        double roll = atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy));
        double sinp = 2.0 * (qw * qy - qz * qx);
        double pitch = asin(sinp > 1.0 ? 1.0 : sinp < -1.0 ? -1.0 : sinp);
        double yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
        double angle = atan2(-e->my, e->target - e->mx) - yaw;
        double cy = cos(yaw), sy_ = sin(yaw);
        if (first) {
            e->z0 = e->z;
            e->potential = potential(e);
            if (PyErr_Occurred()) return -1;
        }
        values[n++] = e->z - e->z0;
        values[n++] = sin(angle);
        values[n++] = cos(angle);
        values[n++] = 0.3 * (cy * v[0] + sy_ * v[1]);
        values[n++] = 0.3 * (cy * v[1] - sy_ * v[0]);
        values[n++] = 0.3 * v[2];
        values[n++] = roll;
        values[n++] = pitch;
        e->pitch = pitch;
    }

    e->joint_excess = 0.0;
    e->at_limit = 0;
    /* getJointStates would ask for the same state again (a request without kinematics or
       velocities changes nothing in the world, PhysicsServerCommandProcessor.cpp): its answer is
       read from this one, where b3GetJointState reads it */
    for (int i = 0; i < e->n_act; i++) {
        int qi = e->q_index[i], ui = e->u_index[i], valid = qi >= 0 && ui >= 0 && qi < MAX_LINKS && ui < MAX_LINKS;
        double u = ((valid ? q_all[qi] : 0.0) - e->mid[i]) * e->inv_half[i];
        double w = 0.1 * (valid ? u_all[ui] : 0.0);
        values[n++] = u;
        values[n++] = w;
        if (w > e->speed_limit || w < -e->speed_limit) e->joint_excess += fabs(w) - e->speed_limit;
        if (u > 0.99 || u < -0.99) e->at_limit += 1; /* AT_LIMIT */
    }
    for (int i = 0; i < e->n_contact; i++) values[n++] = e->flags[i];
    *sum = 0.0;
    for (int i = 0; i < n; i++) {
        *sum += values[i];
        obs[i] = clip(values[i]);
    }
    for (int i = 0; i < e->n_act; i++) e->position[i] = obs[8 + 2 * i];
    return 0;
}

/* A writable C-contiguous float64 buffer of n values, or -1 with an error set. */
static int obs_buffer(PyObject *o, Py_buffer *view, int n) {
    if (PyObject_GetBuffer(o, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (view->itemsize != 8 || strcmp(view->format, "d") != 0 || view->len != 8 * n) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "observation buffer: expected %d float64 values", n);
        return -1;
    }
    return 0;
}

/* start(obs): the first observation, before any step. */
static PyObject *Episode_start(Episode *e, PyObject *o) {
    Py_buffer view;
    double sum;
    int failed;
    if (obs_buffer(o, &view, e->n_obs) < 0) return NULL;
    failed = observe(e, view.buf, 1, &sum);
    PyBuffer_Release(&view);
    if (failed) return NULL;
    Py_RETURN_NONE;
}

enum { GO_ON = 0, ENDED = 1, BAD_ACTION = 2, NOT_FINITE = 3, NOT_FLOAT64 = 4 };

/* step(action, obs): act, step, observe into obs, test the fall, add the reward. GO_ON,
   ENDED, BAD_ACTION (nothing done), NOT_FINITE (obs holds the observation), or NOT_FLOAT64:
   `action` is no 1-D float64 buffer (nothing done; convert it and call again). */
static PyObject *Episode_step(Episode *e, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer act, view;
    const double *a;
    double torque[MAX_LINKS], total = 0.0, sum, reward, new_potential;
    int alive, touched, code = GO_ON;
    Client c = e->client;
    Command cmd;
    struct b3ContactInformation info;

    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(action, obs)");
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &act, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return PyLong_FromLong(NOT_FLOAT64);
    }
    if (act.itemsize != 8 || strcmp(act.format, "d") != 0 || act.ndim != 1) {
        PyBuffer_Release(&act);
        return PyLong_FromLong(NOT_FLOAT64);
    }
    a = act.buf;
    /* ---- act (episode.py: motor_torques, then the torque call and stepSimulation) */
    if (act.len != 8 * e->n_act) code = BAD_ACTION;
    for (int i = 0; code == GO_ON && i < e->n_act; i++) total += a[i];
    if (code == GO_ON && !isfinite(total)) code = BAD_ACTION;
    if (code != GO_ON) {
        PyBuffer_Release(&act);
        return PyLong_FromLong(code);
    }
    for (int i = 0; i < e->n_act; i++) {
        double t = (a[i] > 1.0 ? 1.0 : a[i] < -1.0 ? -1.0 : a[i]) * e->scale[i];
        double u = e->position[i];
        if (e->null_torque && ((u >= 1.0 && t > 0.0) || (u <= -1.0 && t < 0.0))) t = 0.0;
        torque[i] = t;
        if (e->elements) e->effort[i] = e->energy_from_output ? fabs(a[i]) * e->scale[i] : fabs(t);
    }
    PyBuffer_Release(&act);
    cmd = b3.torques(c, e->body, CONTROL_MODE_TORQUE);
    for (int i = 0; i < e->n_act; i++) b3.set_torque(cmd, e->u_index[i], torque[i]);
    b3.submit(c, cmd);
    if (b3.can_submit(c)) b3.submit(c, b3.step(c));
    e->steps += 1;

    /* ---- observe */
    if (obs_buffer(args[1], &view, e->n_obs) < 0) return NULL;
    if (observe(e, view.buf, 0, &sum) < 0) {
        PyBuffer_Release(&view);
        return NULL;
    }
    PyBuffer_Release(&view);
    if (!isfinite(sum)) return PyLong_FromLong(NOT_FINITE);
    /* the fall test sees the previous step's contacts, as in the reference */
    touched = 0;
    for (int i = 0; i < e->n_fall; i++)
        if (e->fall[i] >= 0 && e->fall[i] < MAX_LINKS && e->touching[e->fall[i]]) touched = 1;
    alive = !(e->z < e->min_height || fabs(e->pitch) > e->max_pitch || touched);
    if (!alive) memcpy(e->tested, e->touching, sizeof e->tested);
    cmd = b3.contacts(c);
    if (e->body >= 0) b3.contacts_of_a(cmd, e->body); /* as pybullet.c filters */
    if (e->plane >= 0) b3.contacts_of_b(cmd, e->plane);
    if (b3.status_type(b3.submit(c, cmd)) != CMD_CONTACT_POINT_INFORMATION_COMPLETED) {
        PyErr_SetString(BulletError, "getContactPoints failed.");
        return NULL;
    }
    b3.contact_points(c, &info);
    memset(e->touching, 0, sizeof e->touching);
    for (int i = 0; i < info.m_numContactPoints; i++) {
        int link = info.m_contactPointData[i].m_linkIndexA;
        if (link >= 0 && link < MAX_LINKS) e->touching[link] = 1;
    }
    for (int i = 0; i < e->n_contact; i++) e->flags[i] = e->touching[e->contact[i]] ? 1.0 : 0.0;

    /* ---- reward */
    new_potential = potential(e);
    if (PyErr_Occurred()) return NULL;
    reward = new_potential - e->potential; /* progress toward the target, m/s */
    e->potential = new_potential;
    e->joint_excess /= 10.0;
    reward -= e->speed_coef * e->joint_excess * e->joint_excess + e->limit_penalty * e->at_limit;
    if (e->elements) {
        double body_excess = 0.0, flags = 0.0, effort = 0.0;
        for (int i = 0; i < e->n_contact; i++) {
            if (e->speed[i] > e->body_limit) body_excess += e->speed[i] - e->body_limit;
        }
        body_excess /= 10.0;
        for (int i = 0; i < e->n_contact; i++) flags += e->flags[i];
        for (int i = 0; i < e->n_act; i++) effort += e->effort[i];
        reward -= e->floor_penalty * flags; /* this step's contacts */
        reward -= e->speed_coef * body_excess * body_excess;
        reward -= e->energy_coef * effort;
    }
    e->total += reward;
    return PyLong_FromLong(!alive || e->steps >= e->steps_cap ? ENDED : GO_ON);
}

/* fall_contacts() -> the fall links that touched the plane at the fall test that ended the
   episode (none when it ran to its step cap): with `z` and `pitch`, why it ended */
static PyObject *Episode_fall_contacts(Episode *e, PyObject *unused) {
    PyObject *out = PyList_New(0);
    for (int i = 0; out && i < e->n_fall; i++) {
        int link = e->fall[i];
        if (link >= 0 && link < MAX_LINKS && e->tested[link]) {
            PyObject *item = PyLong_FromLong(link);
            if (!item || PyList_Append(out, item) < 0) Py_CLEAR(out);
            Py_XDECREF(item);
        }
    }
    return out;
}

static PyMethodDef Episode_methods[] = {
    {"start", (PyCFunction)Episode_start, METH_O, "start(obs): the first observation"},
    {"step", (PyCFunction)(void (*)(void))Episode_step, METH_FASTCALL,
     "step(action, obs) -> code: act, step, observe, test the fall, add the reward"},
    {"fall_contacts", (PyCFunction)Episode_fall_contacts, METH_NOARGS,
     "the fall links touching the plane at the test that ended the episode"},
    {NULL},
};

static PyMemberDef Episode_members[] = {
    {"total", T_DOUBLE, offsetof(Episode, total), READONLY, "the return so far"},
    {"steps", T_INT, offsetof(Episode, steps), READONLY, "stepSimulation calls so far"},
    {"z", T_DOUBLE, offsetof(Episode, z), READONLY, "the torso's height, last observed"},
    {"pitch", T_DOUBLE, offsetof(Episode, pitch), READONLY, "the torso's pitch, last observed"},
    {NULL},
};

static PyTypeObject EpisodeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "coevolve.world._bullet.Episode",
    .tp_basicsize = sizeof(Episode),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One episode of one body, stepped through Bullet's C client API.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Episode_init,
    .tp_dealloc = (destructor)Episode_dealloc,
    .tp_methods = Episode_methods,
    .tp_members = Episode_members,
};

static PyMethodDef methods[] = {
    {"bind", bind, METH_O, "bind(path of the loaded pybullet module): find its client table"},
    {"num_joints", num_joints, METH_VARARGS, "num_joints(client, body), as b3GetNumJoints"},
    {NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_bullet", "The compiled episode loop (see _bullet.c).", -1, methods,
};

PyMODINIT_FUNC PyInit__bullet(void) {
    PyObject *m;
    if (PyType_Ready(&EpisodeType) < 0 || !(m = PyModule_Create(&module))) return NULL;
    BulletError = PyErr_NewException("coevolve.world._bullet.BulletError", PyExc_RuntimeError,
                                     NULL);
    Py_INCREF(&EpisodeType);
    Py_XINCREF(BulletError);
    if (!BulletError || PyModule_AddObject(m, "Episode", (PyObject *)&EpisodeType) < 0 ||
        PyModule_AddObject(m, "BulletError", BulletError) < 0 ||
        PyModule_AddIntConstant(m, "GO_ON", GO_ON) < 0 ||
        PyModule_AddIntConstant(m, "ENDED", ENDED) < 0 ||
        PyModule_AddIntConstant(m, "BAD_ACTION", BAD_ACTION) < 0 ||
        PyModule_AddIntConstant(m, "NOT_FINITE", NOT_FINITE) < 0 ||
        PyModule_AddIntConstant(m, "NOT_FLOAT64", NOT_FLOAT64) < 0 ||
        PyModule_AddStringConstant(m, "SOURCE_DIGEST", SOURCE_DIGEST) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
