"""Builds and loads the cffi module of the simulator: ODE (double precision) plus the C step layer
in sim/csrc/, API mode.

Which ODE: the project's build (sim/ode/build_ode.sh, run by .ci/bootstrap.sh: Debian's ODE 0.16.2
source with the tree-structured LCP solver, linked statically) when it is there for the current
recipe; otherwise Debian's libode, with a one-line notice, since the simulator works with it, only
slower (ODE's dense solver; sim/ode/README.md). CPGWALK_ODE=debian forces Debian's, CPGWALK_ODE=project
insists on the project's (an error if it is missing), CPGWALK_ODE=<folder> names another build.

The module is named after a hash of everything that goes into it (cdef, C sources, flags, the
ODE build), so a change rebuilds and a stale build is never loaded. Builds run in a
private temporary directory under build/py/ and the finished extension is moved into place with
an atomic rename, so concurrent builders (parallel tests, several helpers) never see a partial file.
`python -m sim._build` builds and prints the module path.
"""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
BUILD_DIR = REPO / "build" / "py"
CSRC = HERE / "csrc"
C_SOURCES = [CSRC / "simcore.c", CSRC / "agent_servo.c", CSRC / "ode_tree.c"]
CFLAGS = ["-O2", "-std=c99", "-fno-fast-math", "-DdDOUBLE"]   # no fast-math: bit-reproducible
ODE_DIR = HERE / "ode"
ODE_VERSION = "0.16.2"
# the files whose hash names the project's ODE build (sim/ode/build_ode.sh hashes the same ones)
ODE_RECIPE = tuple(ODE_DIR / n for n in ("build_ode.sh", "tree-lcp.patch", "step_tree.h", "cpgwalk_tree.h"))
DEBIAN_ODE_HEADER = Path("/usr/include/ode/version.h")


class OdeConfigError(RuntimeError):
    """libode is missing or was not built with double precision."""


def project_ode_prefix() -> Path:
    """Where sim/ode/build_ode.sh installs the ODE of the current recipe."""
    h = hashlib.sha256(b"".join(p.read_bytes() for p in ODE_RECIPE)).hexdigest()[:16]
    return REPO / "build" / "ode" / f"{ODE_VERSION}-{h}"


def ode_prefix() -> Path | None:
    """The ODE build to link: a folder with include/ode and lib/libode.a, or None for Debian's."""
    choice = os.environ.get("CPGWALK_ODE", "")
    if choice == "debian":
        return None
    pre = project_ode_prefix() if choice in ("", "project") else Path(choice).resolve()
    if (pre / ".done").exists() and (pre / "lib" / "libode.a").exists():
        return pre
    if choice:
        raise OdeConfigError(f"CPGWALK_ODE={choice}: no finished ODE build in {pre} "
                             "(bash sim/ode/build_ode.sh builds the project's)")
    return None


def ode_build() -> str:
    """One line saying which ODE the simulator runs on."""
    pre = ode_prefix()
    if pre is None:
        return "Debian's libode (/usr/lib, ODE's dense Dantzig LCP solver only)"
    return f"the project's ODE {ODE_VERSION} ({pre.relative_to(REPO) if pre.is_relative_to(REPO) else pre}, tree LCP solver)"

# Only what sim/ uses from ODE, plus the C layer. Struct sim_t is declared partially: Python
# touches only these fields (cffi checks offsets and types against the real header).
CDEF = r"""
typedef double dReal;
typedef dReal dVector3[4];
typedef dReal dQuaternion[4];
typedef struct dxWorld *dWorldID;
typedef struct dxSpace *dSpaceID;
typedef struct dxBody *dBodyID;
typedef struct dxGeom *dGeomID;
typedef struct dxJoint *dJointID;
typedef struct dxJointGroup *dJointGroupID;
typedef struct { dReal mass; dVector3 c; dReal I[12]; ...; } dMass;

static const int dParamLoStop, dParamHiStop, dParamVel, dParamFMax, dParamFudgeFactor,
    dParamBounce, dParamCFM, dParamStopERP, dParamStopCFM;

int dInitODE2(unsigned int uiInitFlags);
const char *dGetConfiguration(void);
int dCheckConfiguration(const char *token);
void dRandSetSeed(unsigned long s);
unsigned long dRandGetSeed(void);

dWorldID dWorldCreate(void);
void dWorldSetGravity(dWorldID, dReal x, dReal y, dReal z);
void dWorldSetERP(dWorldID, dReal erp);
void dWorldSetCFM(dWorldID, dReal cfm);
void dWorldSetContactSurfaceLayer(dWorldID, dReal depth);
void dWorldSetAutoDisableFlag(dWorldID, int do_auto_disable);
void dWorldSetQuickStepNumIterations(dWorldID, int num);

dSpaceID dSimpleSpaceCreate(dSpaceID space);
void dSpaceSetCleanup(dSpaceID space, int mode);
dGeomID dCreatePlane(dSpaceID space, dReal a, dReal b, dReal c, dReal d);
dGeomID dCreateBox(dSpaceID space, dReal lx, dReal ly, dReal lz);
dGeomID dCreateSphere(dSpaceID space, dReal radius);
dGeomID dCreateCapsule(dSpaceID space, dReal radius, dReal length);
void dGeomSetBody(dGeomID, dBodyID);
dJointGroupID dJointGroupCreate(int max_size);

dBodyID dBodyCreate(dWorldID);
void dBodySetPosition(dBodyID, dReal x, dReal y, dReal z);
void dBodySetQuaternion(dBodyID, const dQuaternion q);
void dBodySetMass(dBodyID, const dMass *mass);
void dBodyGetMass(dBodyID, dMass *mass);
const dReal *dBodyGetPosition(dBodyID);
const dReal *dBodyGetQuaternion(dBodyID);
int dBodyIsEnabled(dBodyID);
void dBodyEnable(dBodyID);
void dMassSetZero(dMass *);
void dMassSetBoxTotal(dMass *, dReal total_mass, dReal lx, dReal ly, dReal lz);
void dMassSetSphereTotal(dMass *, dReal total_mass, dReal radius);
void dMassSetCapsuleTotal(dMass *, dReal total_mass, int direction, dReal radius, dReal length);

dJointID dJointCreateHinge(dWorldID, dJointGroupID);
dJointID dJointCreateFixed(dWorldID, dJointGroupID);
void dJointAttach(dJointID, dBodyID body1, dBodyID body2);
void dJointSetFixed(dJointID);
void dJointSetHingeAnchor(dJointID, dReal x, dReal y, dReal z);
void dJointSetHingeAxis(dJointID, dReal x, dReal y, dReal z);
void dJointSetHingeParam(dJointID, int parameter, dReal value);
dReal dJointGetHingeParam(dJointID, int parameter);
void dJointGetHingeAnchor(dJointID, dVector3 result);
void dJointGetHingeAnchor2(dJointID, dVector3 result);
void dJointGetHingeAxis(dJointID, dVector3 result);
dReal dJointGetHingeAngle(dJointID);
dBodyID dJointGetBody(dJointID, int index);

#define AGENT_SERVO_MAX ...
typedef struct {
    int n; double kp; double vmax; double dt; int predict;
    double lo[...]; double hi[...]; double last[...];
} agent_servo_t;
#define SIM_LCP_DANTZIG ...
#define SIM_LCP_TREE ...
#define SIM_LCP_CHECK ...
#define SIM_LCP_REFUSE ...
int sim_lcp_available(void);
int sim_lcp_set(dWorldID w, int mode);
int sim_lcp_stats(dWorldID w, double *out);

void agent_servo_command(agent_servo_t *a, const double *q, const double *target,
                         const unsigned char *have, double *v);
double agent_wire_velocity(double v);

#define SIM_LOOP_IN_STEP ...
#define SIM_LOOP_SERVER ...
#define SIM_LOOP_EXTERNAL ...
#define SIM_MAX_BODIES ...
#define SIM_MAX_JOINTS ...
#define SIM_MAX_CONTACTS ...
#define SIM_OUT_MAX ...
typedef struct {
    dWorldID world; dSpaceID space; dGeomID ground; dJointGroupID contacts;
    int n_bodies, n_joints;
    dBodyID body[...];
    double body_mass[...];
    dJointID joint[...];
    int imu_body;
    int foot_body[2];
    dGeomID foot_geom[2];
    int agent_loop; agent_servo_t agent;
    double dt; int quickstep; double kp;
    double vmax[...]; double lo[...]; double hi[...];
    int limit_quirk; int clamp_targets; double target_margin; double lin_drag, ang_drag; double soft_erp, soft_cfm, slip; int max_contacts;
    double gravity[3]; double fall_height; double fall_cos_tilt;
    double target[...]; double ext_vel[...]; unsigned char ext_have[...]; double push_force[3]; int push_steps;
    double vel_cmd[...]; double answer[...]; int have_pending; double perc_q[...]; long steps; double time; int fallen; double fall_time; int n_contacts;
    int broken; int ode_errno; char ode_error[...]; long ode_messages; char ode_last_message[...];
    int n_out;
    int off_time, off_q, off_dq, off_effort, off_target, off_cmd, off_gyro, off_acc;
    int off_foot_force, off_foot_cop, off_foot_n, off_torso_pos, off_torso_quat;
    int off_torso_vel, off_torso_angvel, off_com, off_fallen, off_body_pos, off_body_quat;
    double out[...];
    ...;
} sim_t;
#define SIM_E_BROKEN ...
#define SIM_E_ODE ...
#define SIM_E_DIVERGED ...
void sim_install_handlers(void);
sim_t *sim_new(void);
void sim_free(sim_t *s);
int sim_layout(sim_t *s);
void sim_destroy_world(sim_t *s);
void sim_sense(sim_t *s);
void sim_restart_clock(sim_t *s);
int sim_step(sim_t *s, int n, const double *targets, double *rec, int stop_on_fall);
"""


def _digest() -> str:
    h = hashlib.sha256()
    for part in (CDEF.encode(), " ".join(CFLAGS).encode(), sys.version.encode()):
        h.update(part)
    for p in sorted(CSRC.iterdir()):
        if p.suffix in (".c", ".h"):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    pre = ode_prefix()
    if pre is None:
        if DEBIAN_ODE_HEADER.exists():
            h.update(DEBIAN_ODE_HEADER.read_bytes())
    else:   # the folder names the recipe; the stamp changes with every rebuild of it
        h.update(str(pre).encode())
        h.update((pre / ".done").read_bytes())
    return h.hexdigest()[:16]


def module_name() -> str:
    return f"_sim_ode_{_digest()}"


def _find_built(name: str) -> Path | None:
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = BUILD_DIR / f"{name}{suffix}"
        if p.exists():
            return p
    return None


def build(verbose: bool = False) -> Path:
    """Builds the extension unless a build of the current sources exists; returns its path."""
    name = module_name()
    done = _find_built(name)
    if done is not None:
        return done
    import cffi  # only needed when building

    pre = ode_prefix()
    if pre is None and not DEBIAN_ODE_HEADER.exists():
        raise OdeConfigError(f"{DEBIAN_ODE_HEADER} not found: install libode-dev (bash .ci/bootstrap.sh)")
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=BUILD_DIR))
    try:
        ffi = cffi.FFI()
        ffi.cdef(CDEF)
        if pre is None:
            link: dict[str, Any] = {"libraries": ["ode", "m"], "extra_compile_args": CFLAGS}
        else:   # static: no rpath, and no chance of Debian's libode.so being picked up instead
            link = {"libraries": ["stdc++", "m", "pthread"],
                    "extra_objects": [str(pre / "lib" / "libode.a")],
                    "extra_compile_args": [f for f in CFLAGS if f != "-DdDOUBLE"]
                    + ["-isystem", str(pre / "include"), "-DSIM_ODE_TREE_LCP"]}
        ffi.set_source(name, '#include "simcore.h"\n#include "ode_tree.h"\n',
                       sources=[str(p) for p in C_SOURCES], include_dirs=[str(CSRC)], **link)
        built = Path(ffi.compile(tmpdir=str(tmp), verbose=verbose))
        final = BUILD_DIR / built.name
        os.replace(built, final)   # atomic: a concurrent builder's identical file may be replaced
        return final
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_loaded: tuple[Any, Any] | None = None


def load() -> tuple[Any, Any]:
    """(ffi, lib) of the simulator module, built if needed; checks ODE's precision once."""
    global _loaded
    if _loaded is not None:
        return _loaded
    if ode_prefix() is None and not os.environ.get("CPGWALK_ODE"):
        print(f"sim: no project ODE build in {project_ode_prefix().relative_to(REPO)}: using Debian's libode "
              "(ODE's dense LCP solver, several times slower; bash .ci/bootstrap.sh builds it)", file=sys.stderr)
    path = build()
    spec = importlib.util.spec_from_file_location(module_name(), path)
    assert spec is not None and spec.loader is not None
    mod: ModuleType = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ffi, lib = mod.ffi, mod.lib  # type: ignore[attr-defined]
    if not lib.dInitODE2(0):
        raise OdeConfigError("dInitODE2 failed")
    lib.sim_install_handlers()
    config = ffi.string(lib.dGetConfiguration()).decode()
    # The headers are compiled with dDOUBLE; a single-precision libode would silently corrupt
    # every call, so refuse to run rather than produce wrong physics.
    if not lib.dCheckConfiguration(b"ODE_double_precision"):
        raise OdeConfigError(f"libode is not double precision (dGetConfiguration: {config!r}); "
                             "install Debian's libode-dev (double precision)")
    _loaded = (ffi, lib)
    return _loaded


def ode_configuration() -> str:
    ffi, lib = load()
    return ffi.string(lib.dGetConfiguration()).decode()


if __name__ == "__main__":
    print(build(verbose="-v" in sys.argv))
    print(ode_configuration())
    print(ode_build())
