/*
 * fmi2_guard.c -- a thin FMI 2.0 co-simulation layer in front of pythonfmu's library.
 *
 * pythonfmu 0.7 turns every Python exception into fmi2Fatal and then releases
 * Python objects it releases again on a later fmi2Terminate, which corrupts the
 * host process.  This layer, built by build_fmus.py as binaries/<platform>/<id>.so
 * with pythonfmu's library next to it as pythonfmu-export.so, forwards every call
 * and
 *   - reports a failed call as fmi2Error (the FMU's log message says why), which is
 *     what it is: this instance cannot continue, the process and other instances can.
 *     A call fails when pythonfmu returns fmi2Fatal (a Python exception) or when the
 *     FMU logged an fmi2Error message during it: the project's adapters report bad
 *     input that way, without an exception, so Python stays intact and the instance
 *     can still be reset, restored to a saved state, or freed;
 *   - after a failure answers every call with fmi2Error without forwarding it, and
 *     fmi2FreeInstance frees only this layer's record, so no host can trigger the
 *     double release (the failed Python instance is leaked: a few kB);
 *   - releases pythonfmu's process-wide Python state once, before pythonfmu's own
 *     exit-time code would release it twice (heap corruption at exit, seen as an
 *     occasional abort of the host after a run);
 *   - makes libpython's symbols global when the host has not loaded Python itself
 *     (a C program, a Modelica or Simulink tool), if it can find libpython;
 *   - keeps freed instances in a small pool and hands them out again, reset, to the next
 *     fmi2Instantiate with the same instance name, GUID, resource folder, type and
 *     visibility: each pythonfmu instantiation leaks about 2.5 kB of Python objects in
 *     pythonfmu 0.7's findClass (an MRO list, reprs and bytes objects it never releases,
 *     a sys.path entry), so a host that instantiates and frees in a loop grew without bound.
 *     fmi2Reset gives exactly the state of a fresh instance (pythonfmu re-creates the Python
 *     object), so the host cannot tell the difference.  The library pins itself in memory
 *     (RTLD_NODELETE) so that the pool survives a host that unloads it after every instance
 *     (FMPy does); pythonfmu's library, which this layer loads, never unloads anyway.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "guard_common.h"

enum { OK = 0, FAILED = 1, BROKEN = 2 };

typedef struct Guard {
    fmi2Component inner;
    int failed;                      /* OK; FAILED: an error was reported, Python is intact; BROKEN: fmi2Fatal */
    int error_logged;                /* the FMU logged an error during the current call */
    int host_logging;                /* the host's loggingOn: pythonfmu always logs to us, we filter */
    const fmi2CallbackFunctions *cb; /* the host's callbacks */
    fmi2CallbackFunctions inner_cb;  /* what pythonfmu gets: our logger, the host's memory functions */
    char name[256];
    /* what a pooled instance is matched on */
    char *guid, *resources;
    fmi2Type type;
    fmi2Boolean visible;
    struct Guard *next;               /* in the pool */
} Guard;

static Guard *g_pool = NULL;
static int g_pool_size = 0;
static pthread_mutex_t g_pool_lock = PTHREAD_MUTEX_INITIALIZER;

static void *g_lib = NULL;
static void (*p_finalize)(void) = NULL;

/* pythonfmu releases its static PyState twice at process exit (its C++ static destructor, then its
   library destructor calling finalizePythonInterpreter on the destroyed object), which corrupts the
   heap of the host now and then.  Releasing it here first, from an atexit handler registered after
   pythonfmu's library was loaded (so it runs before that library's static destructors), leaves
   both later releases with nothing to do. */
static void release_pythonfmu_state(void) {
    if (p_finalize) p_finalize();
}

#define FN(name) static name##TYPE *p_##name = NULL;
FN(fmi2GetTypesPlatform) FN(fmi2GetVersion) FN(fmi2SetDebugLogging) FN(fmi2Instantiate) FN(fmi2FreeInstance)
FN(fmi2SetupExperiment) FN(fmi2EnterInitializationMode) FN(fmi2ExitInitializationMode) FN(fmi2Terminate)
FN(fmi2Reset) FN(fmi2GetReal) FN(fmi2GetInteger) FN(fmi2GetBoolean) FN(fmi2GetString) FN(fmi2SetReal)
FN(fmi2SetInteger) FN(fmi2SetBoolean) FN(fmi2SetString) FN(fmi2GetFMUstate) FN(fmi2SetFMUstate)
FN(fmi2FreeFMUstate) FN(fmi2SerializedFMUstateSize) FN(fmi2SerializeFMUstate) FN(fmi2DeSerializeFMUstate)
FN(fmi2GetDirectionalDerivative) FN(fmi2SetRealInputDerivatives) FN(fmi2GetRealOutputDerivatives)
FN(fmi2DoStep) FN(fmi2CancelStep) FN(fmi2GetStatus) FN(fmi2GetRealStatus) FN(fmi2GetIntegerStatus)
FN(fmi2GetBooleanStatus) FN(fmi2GetStringStatus)
#undef FN

static pthread_once_t g_load_once = PTHREAD_ONCE_INIT;

static void load_once(void) {
    void *lib = open_beside_guard((void *)&load_once, "pythonfmu-export.so");
    if (!lib) return;
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    LOAD(fmi2GetTypesPlatform) LOAD(fmi2GetVersion) LOAD(fmi2SetDebugLogging) LOAD(fmi2Instantiate)
    LOAD(fmi2FreeInstance) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2Terminate) LOAD(fmi2Reset) LOAD(fmi2GetReal) LOAD(fmi2GetInteger)
    LOAD(fmi2GetBoolean) LOAD(fmi2GetString) LOAD(fmi2SetReal) LOAD(fmi2SetInteger) LOAD(fmi2SetBoolean)
    LOAD(fmi2SetString) LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSize) LOAD(fmi2SerializeFMUstate) LOAD(fmi2DeSerializeFMUstate)
    LOAD(fmi2GetDirectionalDerivative) LOAD(fmi2SetRealInputDerivatives) LOAD(fmi2GetRealOutputDerivatives)
    LOAD(fmi2DoStep) LOAD(fmi2CancelStep) LOAD(fmi2GetStatus) LOAD(fmi2GetRealStatus) LOAD(fmi2GetIntegerStatus)
    LOAD(fmi2GetBooleanStatus) LOAD(fmi2GetStringStatus)
#undef LOAD
    p_finalize = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    atexit(release_pythonfmu_state);
    g_lib = lib;
}

/* once per process, also when a host instantiates from several threads at the same time */
static int load(void) {
    pthread_once(&g_load_once, load_once);
    return g_lib != NULL && p_fmi2Instantiate != NULL;
}

/* pythonfmu logs through this: remember errors, pass everything on to the host */
static void trampoline(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                       fmi2String message, ...) {
    Guard *g = (Guard *)env;
    char buf[4096];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message ? message : "", ap);
    va_end(ap);
    if (status == fmi2Error || status == fmi2Fatal) g->error_logged = 1;
    if (!g->host_logging && status == fmi2OK) return;   /* debug logging off: only warnings and errors */
    /* hand the text over as the message itself (a host may not expand variadic arguments),
       with '%' doubled for hosts that treat it as a printf format */
    char out[8192];
    size_t j = 0;
    for (size_t i = 0; buf[i] && j + 2 < sizeof(out); i++) {
        if (buf[i] == '%') out[j++] = '%';
        out[j++] = buf[i];
    }
    out[j] = '\0';
    if (g->cb && g->cb->logger) g->cb->logger(g->cb->componentEnvironment, name, status, category, out);
}

static void say(Guard *g, fmi2Status status, const char *msg) {
    if (g->cb && g->cb->logger) g->cb->logger(g->cb->componentEnvironment, g->name, status, "logStatusError", msg);
}

static fmi2Status map(Guard *g, fmi2Status s, const char *fn) {
    if (s == fmi2Fatal || s == fmi2Error || g->error_logged) {
        int was = g->failed;
        g->failed = (s == fmi2Fatal || was == BROKEN) ? BROKEN : FAILED;
        if (was == OK) {
            char msg[320];
            snprintf(msg, sizeof(msg), "%s failed; this instance is stopped (free it, reset it or restore a state)", fn);
            say(g, fmi2Error, msg);
        }
        return fmi2Error;
    }
    return s;
}

#define G ((Guard *)c)
/* after an error only fmi2FreeInstance, fmi2Reset and fmi2SetFMUstate are allowed (FMI 2.0, 2.1.3) */
#define GUARD(fn)                                                                              \
    if (c == NULL) return fmi2Error;                                                           \
    if (G->failed) { say(G, fmi2Error, fn ": instance is stopped after an error"); return fmi2Error; } \
    G->error_logged = 0;
#define GUARD_RECOVER(fn)                                                                      \
    if (c == NULL) return fmi2Error;                                                           \
    if (G->failed == BROKEN) { say(G, fmi2Error, fn ": instance is broken after a fatal error"); return fmi2Error; } \
    G->error_logged = 0;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void destroy(Guard *g) {
    free(g->guid);
    free(g->resources);
    free(g);
}

/* hand the host's callbacks to a (new or pooled) record; pythonfmu keeps a pointer to inner_cb */
static void attach(Guard *g, const fmi2CallbackFunctions *functions, fmi2Boolean loggingOn) {
    g->cb = functions;
    g->inner_cb = *functions;
    g->inner_cb.logger = trampoline;
    g->inner_cb.componentEnvironment = g;
    g->host_logging = loggingOn;
    g->failed = OK;
    g->error_logged = 0;
}

/* a pooled instance with the same identity, reset to the state of a fresh one; NULL if none */
static Guard *from_pool(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                        fmi2String fmuResourceLocation, fmi2Boolean visible) {
    pthread_mutex_lock(&g_pool_lock);
    Guard **link = &g_pool, *g = NULL;
    for (; *link; link = &(*link)->next) {
        Guard *c = *link;
        if (c->type == fmuType && c->visible == visible && same(c->name, instanceName) && same(c->guid, fmuGUID) &&
            same(c->resources, fmuResourceLocation)) {
            *link = c->next;
            g_pool_size--;
            g = c;
            break;
        }
    }
    pthread_mutex_unlock(&g_pool_lock);
    return g;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!load()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "cannot load pythonfmu-export.so (is libpython available? see README)");
        return NULL;
    }
    if (!functions) return NULL;
    Guard *g = from_pool(instanceName, fmuType, fmuGUID, fmuResourceLocation, visible);
    if (g) {
        attach(g, functions, loggingOn);
        if (p_fmi2Reset(g->inner) == fmi2OK && !g->error_logged) {
            p_fmi2SetDebugLogging(g->inner, fmi2True, 0, NULL);
            g->next = NULL;
            return g;
        }
        destroy(g);   /* a reset that fails leaves pythonfmu's instance unusable: leak it, make a new one */
    }
    g = (Guard *)calloc(1, sizeof(Guard));
    if (!g) return NULL;
    attach(g, functions, loggingOn);
    strncpy(g->name, instanceName ? instanceName : "", sizeof(g->name) - 1);
    g->guid = copy(fmuGUID);
    g->resources = copy(fmuResourceLocation);
    g->type = fmuType;
    g->visible = visible;
    /* pythonfmu drops every message when logging is off, errors included: keep it on, filter above */
    g->inner = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &g->inner_cb, visible,
                                 fmi2True);
    if (g->inner == NULL || !g->guid || !g->resources) { destroy(g); return NULL; }
    return g;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    /* after a failure pythonfmu has already released the instance's Python objects and would
       release them again in its destructor: leave that instance alone (a small leak) */
    if (G->failed == BROKEN) { destroy(G); return; }
    G->cb = NULL;   /* the host's callbacks may go away with it: log nothing until reused */
    Guard *g = G, *evicted = NULL;
    int pooled;
    POOL_KEEP(Guard, g, g_pool, g_pool_size, g_pool_lock, pooled, evicted);
    if (evicted) {
        p_fmi2FreeInstance(evicted->inner);
        destroy(evicted);
    }
    if (!pooled) {
        p_fmi2FreeInstance(G->inner);
        destroy(G);
    }
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    GUARD("fmi2SetDebugLogging")
    G->host_logging = on;
    (void)n; (void)cat;
    /* pythonfmu filters messages by the categories, and this layer sees an adapter's error only in the
       log: pythonfmu keeps logging everything, the host's switch filters here */
    return map(G, p_fmi2SetDebugLogging(G->inner, fmi2True, 0, NULL), "fmi2SetDebugLogging");
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) {
    GUARD("fmi2SetupExperiment") return map(G, p_fmi2SetupExperiment(G->inner, td, tol, t0, sd, t1), "fmi2SetupExperiment");
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    GUARD("fmi2EnterInitializationMode")
    return map(G, p_fmi2EnterInitializationMode(G->inner), "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    GUARD("fmi2ExitInitializationMode")
    return map(G, p_fmi2ExitInitializationMode(G->inner), "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) {
    GUARD("fmi2Terminate") return map(G, p_fmi2Terminate(G->inner), "fmi2Terminate");
}
fmi2Status fmi2Reset(fmi2Component c) {
    GUARD_RECOVER("fmi2Reset")
    int was = G->failed;
    G->failed = OK;
    fmi2Status s = map(G, p_fmi2Reset(G->inner), "fmi2Reset");
    if (s != fmi2OK && s != fmi2Warning && was && G->failed != BROKEN) G->failed = was;   /* fatal sticks */
    return s;
}

#define GETSET(fn, T)                                                                          \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {     \
        GUARD(#fn) return map(G, p_##fn(G->inner, vr, nvr, value), #fn);                      \
    }
#define SETC(fn, T)                                                                            \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const T value[]) { \
        GUARD(#fn) return map(G, p_##fn(G->inner, vr, nvr, value), #fn);                      \
    }
GETSET(fmi2GetReal, fmi2Real)
GETSET(fmi2GetInteger, fmi2Integer)
GETSET(fmi2GetBoolean, fmi2Boolean)
GETSET(fmi2GetString, fmi2String)
SETC(fmi2SetReal, fmi2Real)
SETC(fmi2SetInteger, fmi2Integer)
SETC(fmi2SetBoolean, fmi2Boolean)
SETC(fmi2SetString, fmi2String)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    GUARD("fmi2GetFMUstate") return map(G, p_fmi2GetFMUstate(G->inner, s), "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    GUARD_RECOVER("fmi2SetFMUstate")
    int was = G->failed;
    G->failed = OK;
    fmi2Status r = map(G, p_fmi2SetFMUstate(G->inner, s), "fmi2SetFMUstate");
    if (r != fmi2OK && r != fmi2Warning && was && G->failed != BROKEN) G->failed = was;   /* fatal sticks */
    return r;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    GUARD("fmi2FreeFMUstate") return map(G, p_fmi2FreeFMUstate(G->inner, s), "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    GUARD("fmi2SerializedFMUstateSize")
    return map(G, p_fmi2SerializedFMUstateSize(G->inner, s, n), "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    GUARD("fmi2SerializeFMUstate") return map(G, p_fmi2SerializeFMUstate(G->inner, s, b, n), "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    GUARD("fmi2DeSerializeFMUstate")
    return map(G, p_fmi2DeSerializeFMUstate(G->inner, b, n, s), "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]) {
    GUARD("fmi2GetDirectionalDerivative")
    return map(G, p_fmi2GetDirectionalDerivative(G->inner, u, nu, z, nz, dz, dv), "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    GUARD("fmi2SetRealInputDerivatives")
    return map(G, p_fmi2SetRealInputDerivatives(G->inner, vr, nvr, order, value), "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    GUARD("fmi2GetRealOutputDerivatives")
    return map(G, p_fmi2GetRealOutputDerivatives(G->inner, vr, nvr, order, value), "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    GUARD("fmi2DoStep") return map(G, p_fmi2DoStep(G->inner, t, h, noSetPrior), "fmi2DoStep");
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    GUARD("fmi2CancelStep") return map(G, p_fmi2CancelStep(G->inner), "fmi2CancelStep");
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    GUARD("fmi2GetStatus") return map(G, p_fmi2GetStatus(G->inner, k, v), "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    GUARD("fmi2GetRealStatus") return map(G, p_fmi2GetRealStatus(G->inner, k, v), "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    GUARD("fmi2GetIntegerStatus") return map(G, p_fmi2GetIntegerStatus(G->inner, k, v), "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    GUARD("fmi2GetBooleanStatus") return map(G, p_fmi2GetBooleanStatus(G->inner, k, v), "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    GUARD("fmi2GetStringStatus") return map(G, p_fmi2GetStringStatus(G->inner, k, v), "fmi2GetStringStatus");
}
