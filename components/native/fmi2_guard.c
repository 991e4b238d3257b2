/*
 * fmi2_guard.c -- a thin FMI 2.0 co-simulation layer in front of pythonfmu's library.
 *
 * pythonfmu 0.7 turns every Python exception into fmi2Fatal and then releases Python objects it releases
 * again on a later call, which corrupts the host process; it checks no call sequence, no value reference
 * and no NULL pointer.  This layer, built by build_fmus.py for each FMU as binaries/linux64/<id>.so with
 * pythonfmu's library next to it as pythonfmu-export.so, forwards every call and
 *   - answers each call by the FMI 2.0 co-simulation state machine (guard_common.h: one table of masks):
 *     a call outside its states, a value reference that names no variable, a variable that may not be set
 *     now, a NULL where the standard wants a pointer: fmi2Error with a logged reason, nothing
 *     forwarded, the instance unchanged;
 *   - reports a failed call as fmi2Error (pythonfmu returned fmi2Fatal/fmi2Error, or the FMU logged an
 *     error during it: the adapters report bad input that way, without an exception, so Python stays
 *     intact and the instance can still be read, reset, restored to a saved state or freed); after a
 *     fatal error it forwards nothing and fmi2FreeInstance frees only this layer's record (the broken
 *     Python instance is leaked: a few kB);
 *   - passes the FMU's log messages to the host as text, never as a format ('%' doubled for hosts that
 *     expand the FMI 2.0 logger's format);
 *   - owns the FMU states it hands out (a registry: a state freed twice, stale, or of another FMU build is
 *     refused; fmi2FreeFMUstate sets the host's pointer to NULL; fmi2GetFMUstate into an existing state
 *     updates it in place) and serialises them with a header and hash (garbage bytes never reach Python);
 *   - releases pythonfmu's process-wide Python state once, before pythonfmu's own exit-time code would
 *     release it twice (heap corruption at exit, seen as an occasional abort of the host after a run);
 *   - loads libpython when the host has not loaded Python itself (a C program, a Modelica or Simulink tool):
 *     HYDROSERVO_LIBPYTHON, then the libpython the FMU was built with, then the usual names;
 *   - keeps freed instances in a small pool and hands them out again, reset, to the next fmi2Instantiate
 *     with the same instance name, GUID, resource folder, type and visibility (each pythonfmu
 *     instantiation leaks about 2.5 kB in pythonfmu 0.7's findClass);
 *   - runs once per process and build: the first copy loaded is the core and pins itself; a copy of the
 *     same build loaded from another folder forwards to it and unmaps when the host unloads it, so
 *     pythonfmu's library is mapped once, however often a host extracts the FMU anew.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "guard_common.h"


typedef struct Guard {
    GuardBase b;
    fmi2Component inner;
    const fmi2CallbackFunctions *cb; /* the host's callbacks: &host_cb, or NULL once freed */
    fmi2CallbackFunctions host_cb;   /* a copy of them (the host's struct may go away) */
    fmi2CallbackFunctions inner_cb;  /* what pythonfmu gets: our logger, the host's memory functions */
    char name[256];
    char *iname;                      /* the whole instance name (to make a new instance after a fatal error) */
    /* what a pooled instance is matched on */
    char *guid, *resources;
    fmi2Type type;
    fmi2Boolean visible;
    struct Guard *next;               /* in the pool */
} Guard;

/* the symbol a later copy of this build looks for to find the core (guard_common.h: core_route) */
const int hydroservo_guard_anchor = 2;

static Guard *g_pool = NULL;
static int g_pool_size = 0;
static pthread_mutex_t g_pool_lock = PTHREAD_MUTEX_INITIALIZER;

#define EACH_FUNCTION(X)                                                                                      \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)                     \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) \
    X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean)  \
    X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative)                      \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep)           \
    X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus)                    \
    X(fmi2GetStringStatus)
/* p_: pythonfmu's functions (in the core); q_: the core's own exports (in a copy that forwards) */
#define FN(name) static name##TYPE *p_##name = NULL; static name##TYPE *q_##name = NULL;
EACH_FUNCTION(FN)
#undef FN

static void resolve_core(void *h) {
#define RESOLVE(name) q_##name = (name##TYPE *)dlsym(h, #name);
    EACH_FUNCTION(RESOLVE)
#undef RESOLVE
}

static void bind_library(void *lib) {
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    EACH_FUNCTION(LOAD)
#undef LOAD
}

static int load(const char *resources) {
    return load_library("pythonfmu-export.so", "linux64", resources, bind_library) && p_fmi2Instantiate != NULL;
}

/* the host's FMI 2.0 logger takes a printf format: hand text over with '%' doubled, as the format itself */
static void to_host(Guard *g, fmi2String name, fmi2Status status, fmi2String category, const char *text) {
    if (!g->cb || !g->cb->logger) return;
    size_t n = strlen(text ? text : "");
    char small[1024], *out = 2 * n + 1 <= sizeof(small) ? small : (char *)malloc(2 * n + 1);
    if (!out) return;
    size_t j = 0;
    for (size_t i = 0; i < n; i++) {   /* '%' is a format directive, '#' opens a variable reference (FMI 2.0) */
        if (text[i] == '%' || text[i] == '#') out[j++] = text[i];
        out[j++] = text[i];
    }
    out[j] = '\0';
    int was = g->b.busy;
    g->b.busy = 1;   /* the host's logger must not call back into this instance */
    g->cb->logger(g->cb->componentEnvironment, name, status, category ? category : "", out);
    g->b.busy = was;
    if (out != small) free(out);
}

/* pythonfmu logs through this.  Its message is finished text (pythonfmu passes no arguments): it is never
   used as a format here, whatever '%' the instance name or a value put into it. */
static void trampoline(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                       fmi2String message, ...) {
    Guard *g = (Guard *)env;
    if (status == fmi2Error || status == fmi2Fatal) g->b.error_logged = 1;
    if (!g->b.host_logging && status == fmi2OK) return;   /* debug logging off: only warnings and errors */
    to_host(g, name, status, category, message);
}

static void say_base(GuardBase *b, int status, const char *msg) {
    Guard *g = (Guard *)b;
    to_host(g, g->name, (fmi2Status)status, "logStatusError", msg);
}

#define G ((Guard *)c)
/* a call of an instance: NULL is refused; ``mask``: the states the call is allowed in */
#define BEGIN(fn, mask)                                                                        \
    if (c == NULL) return fmi2Error;                                                           \
    if (!allowed(&G->b, (mask), fn)) return fmi2Error;                                         \
    G->b.error_logged = 0;
#define FINISH(fn, call) ((fmi2Status)FORWARDED(&G->b, fn, call))

/* the exchange block (guard_common.h, link_with): hand its address to the adapter */
static int set_link(GuardBase *b, const unsigned int vr[2], const double v[2]) {
    return (int)p_fmi2SetReal(((Guard *)b)->inner, vr, 2, v);
}
static void link_block(Guard *g) { link_with(&g->b, set_link); }

/* pythonfmu delivers an instance's log queue after any call: a zero-length get, after a direct step */
static int flush_log(GuardBase *b) {
    const fmi2ValueReference none[1] = {0};
    fmi2Real unused[1];
    return (int)p_fmi2GetReal(((Guard *)b)->inner, none, 0, unused);
}

/* before a call into Python other than a step: the inputs set into the block, forwarded; 0 if that failed */
static int sync(Guard *g, const char *fn, int keep_fresh) {
    if (!native_pull(&g->b, fn)) {   /* after native steps: failed (said); the adapter's message delivered */
        flush_log(&g->b);
        g->b.busy = 1;
        finish(&g->b, HS_ERROR, fn);
        return 0;
    }
    double v[N_VARS];
    size_t n = pending_inputs(&g->b, v, keep_fresh), m;
    return n == 0 || FORWARDED(&g->b, fn, p_fmi2SetReal(g->inner, input_vrs(&m), n, v)) <= HS_WARNING;
}
#define SYNC(fn, keep_fresh) if (!sync(G, (fn), (keep_fresh))) return fmi2Error;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void destroy(Guard *g) {
    free(g->iname);
    free(g->guid);
    free(g->resources);
    free(g);
}

/* hand the host's callbacks to a (new or pooled) record; pythonfmu keeps a pointer to inner_cb */
static void attach(Guard *g, const fmi2CallbackFunctions *functions, fmi2Boolean loggingOn) {
    g->host_cb = *functions;
    g->cb = &g->host_cb;
    g->inner_cb = *functions;
    g->inner_cb.logger = trampoline;
    g->inner_cb.componentEnvironment = g;
    base_attach(&g->b, loggingOn, say_base);
}

/* free a pooled instance for good: pythonfmu's instance and this layer's record */
static void release(Guard *g) {
    p_fmi2FreeInstance(g->inner);
    destroy(g);
}

static void sweep_pool(void) { POOL_SWEEP(Guard, g_pool, g_pool_size, g_pool_lock, release); }

/* a pooled instance with the same identity, taken out of the pool (the caller resets it); NULL if none */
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
    if (!g) sweep_pool();
    return g;
}

static void refuse_instantiate(const fmi2CallbackFunctions *f, fmi2String name, const char *why) {
    if (f && f->logger) {
        Guard tmp;
        memset(&tmp, 0, sizeof(tmp));
        tmp.cb = f;
        to_host(&tmp, name ? name : "", fmi2Error, "logStatusError", why);
    }
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ROUTE(fmi2Instantiate, (instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn));
    if (!functions) return NULL;
    if (!name_ok(instanceName)) { refuse_instantiate(functions, instanceName, "fmi2Instantiate: the instance name is NULL or empty"); return NULL; }
    if (fmuType != fmi2CoSimulation) { refuse_instantiate(functions, instanceName, "fmi2Instantiate: this FMU is co-simulation only"); return NULL; }
    /* the GUID is not compared with the build's: an exported copy of the FMU carries a GUID of its own
       (libcosim keeps one extraction per GUID) and runs the same binary */
    if (!fmuGUID) { refuse_instantiate(functions, instanceName, "fmi2Instantiate: the GUID is NULL"); return NULL; }
    if (!fmuResourceLocation || !*fmuResourceLocation) {
        refuse_instantiate(functions, instanceName, "fmi2Instantiate: fmuResourceLocation is NULL or empty (this FMU needs its resources)");
        return NULL;
    }
    if (g_finalized) return NULL;
    if (!load(fmuResourceLocation)) { refuse_instantiate(functions, instanceName, g_load_error); return NULL; }
    Guard *g = from_pool(instanceName, fmuType, fmuGUID, fmuResourceLocation, visible);
    if (g) {
        attach(g, functions, loggingOn);
        fmi2Status r = p_fmi2Reset(g->inner);
        if (r == fmi2OK && !g->b.error_logged) {
            p_fmi2SetDebugLogging(g->inner, fmi2True, 0, NULL);
            g->next = NULL;
            link_block(g);
            return g;
        }
        if (r != fmi2Fatal) p_fmi2FreeInstance(g->inner);   /* after Fatal pythonfmu's objects are gone: leak it */
        destroy(g);
    }
    g = (Guard *)calloc(1, sizeof(Guard));
    if (!g) return NULL;
    attach(g, functions, loggingOn);
    snprintf(g->name, sizeof(g->name), "%s", instanceName);
    g->iname = copy(instanceName);
    g->guid = copy(fmuGUID);
    g->resources = copy(fmuResourceLocation);
    g->type = fmuType;
    g->visible = visible;
    /* pythonfmu drops every message when logging is off, errors included: keep it on, filter above */
    g->inner = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &g->inner_cb, visible,
                                 fmi2True);
    if (g->inner == NULL || !g->guid || !g->resources || !g->iname) {
        if (g->inner == NULL)
            refuse_instantiate(functions, instanceName, "fmi2Instantiate: pythonfmu could not create the instance (see "
                               "the message before); a C host may have loaded a libpython without numpy/scipy: set "
                               "HYDROSERVO_LIBPYTHON");
        destroy(g);
        return NULL;
    }
    link_block(g);
    return g;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!route_self()) { q_fmi2FreeInstance(c); return; }
    if (c == NULL || g_finalized) return;
    if (G->b.state == ST_POOLED || G->b.busy) return;   /* freed twice, or from inside its own logger: ignored */
    /* after a fatal error pythonfmu has already released the instance's Python objects and would
       release them again in its destructor: leave that instance alone (a small leak) */
    if (G->b.state == ST_BROKEN) { destroy(G); return; }
    G->b.state = ST_POOLED;
    G->cb = NULL;   /* the host's callbacks may go away with it: log nothing until reused */
    Guard *g = G, *evicted = NULL;
    int pooled;
    POOL_KEEP(Guard, g, g_pool, g_pool_size, g_pool_lock, pooled, evicted);
    if (evicted) release(evicted);
    if (!pooled) release(G);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    ROUTE(fmi2SetDebugLogging, (c, on, n, cat));
    BEGIN("fmi2SetDebugLogging", MASK_DEBUG_LOGGING)
    (void)n; (void)cat;
    /* pythonfmu filters messages by the categories, and this layer sees an adapter's error only in the
       log: pythonfmu keeps logging everything, the host's switch filters here */
    G->b.host_logging = on;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) {
    ROUTE(fmi2SetupExperiment, (c, td, tol, t0, sd, t1));
    BEGIN("fmi2SetupExperiment", MASK_SETUP_EXPERIMENT)
    SYNC("fmi2SetupExperiment", 0)
    return FINISH("fmi2SetupExperiment", p_fmi2SetupExperiment(G->inner, td, tol, t0, sd, t1));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ROUTE(fmi2EnterInitializationMode, (c));
    BEGIN("fmi2EnterInitializationMode", MASK_ENTER_INIT)
    SYNC("fmi2EnterInitializationMode", 0)
    fmi2Status s = FINISH("fmi2EnterInitializationMode", p_fmi2EnterInitializationMode(G->inner));
    if (s <= fmi2Warning) G->b.state = ST_INIT;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ROUTE(fmi2ExitInitializationMode, (c));
    BEGIN("fmi2ExitInitializationMode", MASK_EXIT_INIT)
    SYNC("fmi2ExitInitializationMode", 0)    /* the adapter writes its outputs into the block at the exit */
    fmi2Status s = FINISH("fmi2ExitInitializationMode", p_fmi2ExitInitializationMode(G->inner));
    if (s <= fmi2Warning) G->b.state = ST_STEP;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ROUTE(fmi2Terminate, (c));
    BEGIN("fmi2Terminate", MASK_TERMINATE)
    SYNC("fmi2Terminate", 0)
    fmi2Status s = FINISH("fmi2Terminate", p_fmi2Terminate(G->inner));
    if (s <= fmi2Warning) G->b.state = ST_TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ROUTE(fmi2Reset, (c));
    BEGIN("fmi2Reset", MASK_RESET)
    if (G->b.state == ST_BROKEN) {   /* pythonfmu's instance is gone: leak it and make a new one */
        fmi2Component fresh = p_fmi2Instantiate(G->iname, G->type, G->guid, G->resources, &G->inner_cb, G->visible, fmi2True);
        if (fresh == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2Reset: a new instance could not be made (is the extraction folder gone?)"); return fmi2Error; }
        G->inner = fresh;
        G->b.state = ST_INSTANTIATED;
        G->b.inputs_known = 0;
        link_block(G);
        return fmi2OK;
    }
    G->b.state = ST_INSTANTIATED;   /* a failed reset leaves the instance stopped (finish) */
    G->b.inputs_known = 0;
    G->b.linked = 0;                /* inputs set into the block die with the old Python object */
    G->b.direct_fn = G->b.direct_self = NULL;   /* and so does the direct step's: a failed reset must not step it */
    native_forget(&G->b);                       /* and the native step's memory, the adapter's */
    fmi2Status s = FINISH("fmi2Reset", p_fmi2Reset(G->inner));
    if (s <= fmi2Warning) link_block(G);
    return s;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ROUTE(fmi2GetReal, (c, vr, nvr, value));
    BEGIN("fmi2GetReal", MASK_GET_VALUES_FMI2)
    if (!check_real_vrs(&G->b, vr, nvr, 0, "fmi2GetReal")) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (value == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2GetReal: the value array is NULL"); return fmi2Error; }
    if (fast_get(&G->b, vr, nvr, value)) return fmi2OK;
    SYNC("fmi2GetReal", 1)
    return FINISH("fmi2GetReal", p_fmi2GetReal(G->inner, vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ROUTE(fmi2SetReal, (c, vr, nvr, value));
    BEGIN("fmi2SetReal", MASK_SET_VALUES)
    if (!check_real_vrs(&G->b, vr, nvr, 1, "fmi2SetReal")) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (value == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2SetReal: the value array is NULL"); return fmi2Error; }
    if (fast_set(&G->b, vr, nvr, value)) return fmi2OK;
    SYNC("fmi2SetReal", 0)
    unsigned int cvr[N_VARS];
    double cval[N_VARS];
    long m = inputs_changed(&G->b, vr, nvr, value, cvr, cval);
    if (m == 0) return fmi2OK;                       /* the FMU holds these values already */
    if (m > 0) { vr = cvr; value = cval; nvr = (size_t)m; }
    fmi2Status s = FINISH("fmi2SetReal", p_fmi2SetReal(G->inner, vr, nvr, value));
    if (s <= fmi2Warning) inputs_took(&G->b, vr, nvr, value);
    return s;
}

#define TYPED_GET(fn, T, type)                                                                 \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {     \
        ROUTE(fn, (c, vr, nvr, value));                                                        \
        BEGIN(#fn, MASK_GET_VALUES_FMI2)                                                       \
        (void)value;                                                                           \
        return check_no_vrs(&G->b, vr, nvr, type, #fn) ? fmi2OK : fmi2Error;                   \
    }
#define TYPED_SET(fn, T, type)                                                                 \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const T value[]) { \
        ROUTE(fn, (c, vr, nvr, value));                                                        \
        BEGIN(#fn, MASK_SET_VALUES)                                                            \
        (void)value;                                                                           \
        return check_no_vrs(&G->b, vr, nvr, type, #fn) ? fmi2OK : fmi2Error;                   \
    }
TYPED_GET(fmi2GetInteger, fmi2Integer, "Integer")
TYPED_GET(fmi2GetBoolean, fmi2Boolean, "Boolean")
TYPED_GET(fmi2GetString, fmi2String, "String")
TYPED_SET(fmi2SetInteger, fmi2Integer, "Integer")
TYPED_SET(fmi2SetBoolean, fmi2Boolean, "Boolean")
TYPED_SET(fmi2SetString, fmi2String, "String")

/* ---- FMU states ------------------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    ROUTE(fmi2GetFMUstate, (c, s));
    BEGIN("fmi2GetFMUstate", MASK_GET_STATE)
    if (s == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2GetFMUstate: FMUstate is NULL"); return fmi2Error; }
    HState *old = NULL;
    if (*s != NULL) {   /* FMI 2.0: a state returned before, to be updated */
        if (!state_known(*s)) { G->b.say(&G->b, HS_ERROR, "fmi2GetFMUstate: *FMUstate is not a state of this FMU"); return fmi2Error; }
        old = (HState *)*s;
    }
    SYNC("fmi2GetFMUstate", 1)
    fmi2FMUstate inner = NULL;
    fmi2Status r = FINISH("fmi2GetFMUstate", p_fmi2GetFMUstate(G->inner, &inner));
    if (r > fmi2Warning) return r;
    if (old) {
        fmi2FMUstate prev = old->inner;
        old->inner = inner;
        old->mode = G->b.state;
        p_fmi2FreeFMUstate(G->inner, &prev);
        return r;
    }
    HState *h = state_new(inner, G->b.state);
    if (!h) { p_fmi2FreeFMUstate(G->inner, &inner); G->b.say(&G->b, HS_ERROR, "fmi2GetFMUstate: out of memory"); return fmi2Error; }
    *s = h;
    return r;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    ROUTE(fmi2SetFMUstate, (c, s));
    BEGIN("fmi2SetFMUstate", MASK_SET_STATE)
    if (!state_known(s)) { G->b.say(&G->b, HS_ERROR, "fmi2SetFMUstate: not a state of this FMU (or freed)"); return fmi2Error; }
    HState *h = (HState *)s;
    /* the restore replaces the variables, the clock and the state a pull brings: a failed pull (said, as a
       warning) does not stop it */
    if (!native_pull_at(&G->b, "fmi2SetFMUstate", HS_WARNING)) {
        flush_log(&G->b);
        G->b.error_logged = 0;
    }
    SYNC("fmi2SetFMUstate", 0)
    G->b.state = h->mode;   /* the state it was taken in; a failed restore leaves the instance stopped */
    G->b.inputs_known = 0;
    return FINISH("fmi2SetFMUstate", p_fmi2SetFMUstate(G->inner, h->inner));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    ROUTE(fmi2FreeFMUstate, (c, s));
    if (c == NULL) return fmi2Error;
    if (g_finalized) return fmi2OK;                        /* Python is gone: nothing can be released */
    if (G->b.busy || G->b.state == ST_POOLED) return fmi2Error;
    if (s == NULL || *s == NULL) return fmi2OK;   /* nothing to free */
    if (!state_known(*s)) { G->b.say(&G->b, HS_ERROR, "fmi2FreeFMUstate: not a state of this FMU (or freed already)"); return fmi2Error; }
    HState *h = (HState *)*s;
    if (G->b.state != ST_BROKEN) p_fmi2FreeFMUstate(G->inner, &h->inner);   /* broken: leak the Python object */
    state_forget(h);
    *s = NULL;   /* FMI 2.0: a second free is then harmless */
    return fmi2OK;
}

/* pythonfmu's serialised bytes of ``h`` into a malloc'd buffer (NULL on failure) */
static unsigned char *payload_of(Guard *g, HState *h, size_t *n, const char *fn) {
    size_t size = 0;
    if (FORWARDED(&g->b, fn, p_fmi2SerializedFMUstateSize(g->inner, h->inner, &size)) > HS_WARNING) return NULL;
    unsigned char *buf = (unsigned char *)malloc(size ? size : 1);
    if (!buf) return NULL;
    if (FORWARDED(&g->b, fn, p_fmi2SerializeFMUstate(g->inner, h->inner, (fmi2Byte *)buf, size)) > HS_WARNING) { free(buf); return NULL; }
    *n = size;
    return buf;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    ROUTE(fmi2SerializedFMUstateSize, (c, s, n));
    BEGIN("fmi2SerializedFMUstateSize", MASK_STATE_OBJECT)
    if (n == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2SerializedFMUstateSize: size is NULL"); return fmi2Error; }
    if (!state_known(s)) { G->b.say(&G->b, HS_ERROR, "fmi2SerializedFMUstateSize: not a state of this FMU"); return fmi2Error; }
    size_t size = 0;
    fmi2Status r = FINISH("fmi2SerializedFMUstateSize", p_fmi2SerializedFMUstateSize(G->inner, ((HState *)s)->inner, &size));
    if (r <= fmi2Warning) *n = size + STATE_HEADER;
    return r;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    ROUTE(fmi2SerializeFMUstate, (c, s, b, n));
    BEGIN("fmi2SerializeFMUstate", MASK_STATE_OBJECT)
    if (!state_known(s)) { G->b.say(&G->b, HS_ERROR, "fmi2SerializeFMUstate: not a state of this FMU"); return fmi2Error; }
    if (b == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2SerializeFMUstate: the byte array is NULL"); return fmi2Error; }
    size_t size = 0;
    unsigned char *payload = payload_of(G, (HState *)s, &size, "fmi2SerializeFMUstate");
    if (!payload) return fmi2Error;
    if (n < size + STATE_HEADER) {
        free(payload);
        G->b.say(&G->b, HS_ERROR, "fmi2SerializeFMUstate: the buffer is smaller than fmi2SerializedFMUstateSize (refused)");
        return fmi2Error;
    }
    header_write((unsigned char *)b, ((HState *)s)->mode, payload, size);
    memcpy(b + STATE_HEADER, payload, size);
    free(payload);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    ROUTE(fmi2DeSerializeFMUstate, (c, b, n, s));
    BEGIN("fmi2DeSerializeFMUstate", MASK_STATE_OBJECT)
    if (s == NULL) { G->b.say(&G->b, HS_ERROR, "fmi2DeSerializeFMUstate: FMUstate is NULL"); return fmi2Error; }
    if (*s != NULL && !state_known(*s)) { G->b.say(&G->b, HS_ERROR, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this FMU"); return fmi2Error; }
    int mode = 0;
    size_t size = 0;
    const unsigned char *payload = header_read((const unsigned char *)b, n, &mode, &size);
    if (!payload) { G->b.say(&G->b, HS_ERROR, "fmi2DeSerializeFMUstate: the bytes are not a serialised state of this FMU (refused)"); return fmi2Error; }
    fmi2FMUstate inner = NULL;
    fmi2Status r = FINISH("fmi2DeSerializeFMUstate", p_fmi2DeSerializeFMUstate(G->inner, (const fmi2Byte *)payload, size, &inner));
    if (r > fmi2Warning) return r;
    if (*s != NULL) {
        HState *h = (HState *)*s;
        fmi2FMUstate prev = h->inner;
        h->inner = inner;
        h->mode = mode;
        p_fmi2FreeFMUstate(G->inner, &prev);
        return r;
    }
    HState *h = state_new(inner, mode);
    if (!h) { p_fmi2FreeFMUstate(G->inner, &inner); return fmi2Error; }
    *s = h;
    return r;
}

/* ---- what this FMU does not support: refused, the instance unchanged ---------------------------------- */
#define UNSUPPORTED(fn, why)                                                                   \
    if (c == NULL) return fmi2Error;                                                           \
    if (!allowed(&G->b, ST_ANY, fn)) return fmi2Error;                                         \
    G->b.say(&G->b, HS_ERROR, fn " is not supported by this FMU (" why ")");                   \
    return fmi2Error;

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]) {
    ROUTE(fmi2GetDirectionalDerivative, (c, u, nu, z, nz, dz, dv));
    UNSUPPORTED("fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false")
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ROUTE(fmi2SetRealInputDerivatives, (c, vr, nvr, order, value));
    UNSUPPORTED("fmi2SetRealInputDerivatives", "canInterpolateInputs is false")
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ROUTE(fmi2GetRealOutputDerivatives, (c, vr, nvr, order, value));
    UNSUPPORTED("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0")
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    ROUTE(fmi2CancelStep, (c));
    UNSUPPORTED("fmi2CancelStep", "fmi2DoStep never returns fmi2Pending")
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    ROUTE(fmi2DoStep, (c, t, h, noSetPrior));
    BEGIN("fmi2DoStep", MASK_DO_STEP)
    if (!G->b.inputs_known) {   /* after an instantiation, reset or restore: what the FMU holds now */
        size_t n;
        const unsigned int *vrs = input_vrs(&n);
        double held[N_VARS];
        if (n > 0 && FINISH("fmi2DoStep", p_fmi2GetReal(G->inner, vrs, n, held)) > fmi2Warning) return fmi2Error;
        for (size_t i = 0; i < n; i++) G->b.value[vrs[i]] = held[i];
        G->b.inputs_known = 1;
    }
    if (!inputs_finite(&G->b, G->iname, t)) { G->b.busy = 1; return (fmi2Status)finish(&G->b, HS_ERROR, "fmi2DoStep"); }
    G->b.value[N_VARS + XW_FRESH] = 0.0;    /* the adapter sets it again with the step's outputs */
    if (G->b.direct_fn)                     /* the direct step (guard_common.h) */
        return (fmi2Status)finish(&G->b, direct_run(&G->b, t, h, flush_log, "fmi2DoStep"), "fmi2DoStep");
    G->b.direct_used = 0;                   /* pythonfmu's own lastSuccessfulTime is current again */
    return FINISH("fmi2DoStep", p_fmi2DoStep(G->inner, t, h, noSetPrior));
}

/* status inquiries: fmi2LastSuccessfulTime and fmi2Terminated are answered (by pythonfmu); the others,
   which concern asynchronous steps this FMU never makes, return fmi2Discard as FMI 2.0 says */
#define STATUS_BEGIN(fn, v)                                                                    \
    BEGIN(fn, MASK_STEP_STATUS)                                                                \
    if ((v) == NULL) { G->b.say(&G->b, HS_ERROR, fn ": the value pointer is NULL"); return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    ROUTE(fmi2GetStatus, (c, k, v));
    STATUS_BEGIN("fmi2GetStatus", v)
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    ROUTE(fmi2GetRealStatus, (c, k, v));
    STATUS_BEGIN("fmi2GetRealStatus", v)
    if (k != fmi2LastSuccessfulTime || G->b.state == ST_BROKEN) return fmi2Discard;
    if (G->b.direct_used) { *v = G->b.last_time; return fmi2OK; }   /* the direct steps' own record */
    return p_fmi2GetRealStatus(G->inner, k, v) == fmi2OK ? fmi2OK : fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    ROUTE(fmi2GetIntegerStatus, (c, k, v));
    STATUS_BEGIN("fmi2GetIntegerStatus", v)
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    ROUTE(fmi2GetBooleanStatus, (c, k, v));
    STATUS_BEGIN("fmi2GetBooleanStatus", v)
    if (k != fmi2Terminated || G->b.state == ST_BROKEN) return fmi2Discard;
    return p_fmi2GetBooleanStatus(G->inner, k, v) == fmi2OK ? fmi2OK : fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    ROUTE(fmi2GetStringStatus, (c, k, v));
    STATUS_BEGIN("fmi2GetStringStatus", v)
    return fmi2Discard;
}
