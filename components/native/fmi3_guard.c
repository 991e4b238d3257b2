/*
 * fmi3_guard.c -- a thin FMI 3.0 co-simulation layer in front of pythonfmu3's library.
 *
 * pythonfmu3 0.3.4 behaves as pythonfmu 0.7 does (measured, see docs): a Python exception makes the call
 * return fmi3Fatal after pythonfmu3 released the instance's Python objects, which it uses again on the next
 * call and releases again in fmi3FreeInstance: the host process then crashes.  It ignores what
 * exit_initialization_mode and the setters return, forwards Model Exchange calls it cannot answer (and
 * crashes in them), and throws C++ exceptions through C for what it leaves unimplemented.  This layer,
 * built by build_fmus.py for each FMU as binaries/x86_64-linux/<id>.so with pythonfmu3's library next to it
 * as pythonfmu3-export.so, does for FMI 3.0 what fmi2_guard.c does for FMI 2.0, with the same table of
 * allowed calls and the same checks (guard_common.h):
 *   - a call outside its states, a bad value reference, a variable that may not be set now, nValues that
 *     differ from nValueReferences (all variables are scalars), a NULL where a pointer is required: fmi3Error with a logged reason, nothing forwarded, the instance unchanged;
 *   - every function a co-simulation instance of this FMU does not support (Model Exchange, Scheduled
 *     Execution, event mode, clocks, configuration mode, derivatives, dependencies, types other than
 *     Float64) answers fmi3Error here, without reaching pythonfmu3, and leaves the instance usable;
 *   - a failed call is fmi3Error and stops the instance until fmi3Reset, fmi3SetFMUState or free (getters
 *     stay allowed, for diagnostics); after an fmi3Fatal from pythonfmu3 nothing is forwarded and free
 *     releases only this layer's record;
 *   - FMU states are the guard's (registry, in-place update, header and hash on serialised bytes);
 *   - pythonfmu3's process-wide Python state is released once at exit; libpython is loaded for C hosts;
 *     freed instances are pooled; one core per process and build (see fmi2_guard.c).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "guard_common.h"


typedef struct Guard {
    GuardBase b;
    fmi3Instance inner;
    fmi3InstanceEnvironment env;         /* the host's */
    fmi3LogMessageCallback logger;       /* the host's */
    char name[256];
    char *iname;                         /* the whole instance name (to make a new instance after a fatal error) */
    char *token, *resources;             /* what a pooled instance is matched on */
    fmi3Boolean visible;
    struct Guard *next;                  /* in the pool */
} Guard;

const int hydroservo_guard_anchor = 3;

static Guard *g_pool = NULL;
static int g_pool_size = 0;
static pthread_mutex_t g_pool_lock = PTHREAD_MUTEX_INITIALIZER;


/* what is forwarded to pythonfmu3 (p_) */
#define INNER_FUNCTIONS(X)                                                                                    \
    X(fmi3SetDebugLogging) X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3Terminate) X(fmi3Reset) X(fmi3GetFloat64) X(fmi3SetFloat64)          \
    X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize)                  \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3DoStep)
/* every exported function that a later copy forwards to the core (q_) */
#define EACH_FUNCTION(X)                                                                                      \
    INNER_FUNCTIONS(X) X(fmi3InstantiateModelExchange) X(fmi3InstantiateScheduledExecution)                  \
    X(fmi3EnterEventMode) X(fmi3GetFloat32) X(fmi3GetInt8) X(fmi3GetUInt8) X(fmi3GetInt16) X(fmi3GetUInt16)  \
    X(fmi3GetInt32) X(fmi3GetUInt32) X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean) X(fmi3GetString)     \
    X(fmi3GetBinary) X(fmi3GetClock) X(fmi3SetFloat32) X(fmi3SetInt8) X(fmi3SetUInt8) X(fmi3SetInt16)        \
    X(fmi3SetUInt16) X(fmi3SetInt32) X(fmi3SetUInt32) X(fmi3SetInt64) X(fmi3SetUInt64) X(fmi3SetBoolean)     \
    X(fmi3SetString) X(fmi3SetBinary) X(fmi3SetClock) X(fmi3GetNumberOfVariableDependencies)                \
    X(fmi3GetVariableDependencies) X(fmi3GetDirectionalDerivative) X(fmi3GetAdjointDerivative)               \
    X(fmi3EnterConfigurationMode) X(fmi3ExitConfigurationMode) X(fmi3GetIntervalDecimal)                     \
    X(fmi3GetIntervalFraction) X(fmi3GetShiftDecimal) X(fmi3GetShiftFraction) X(fmi3SetIntervalDecimal)      \
    X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) X(fmi3EvaluateDiscreteStates)  \
    X(fmi3UpdateDiscreteStates) X(fmi3EnterContinuousTimeMode) X(fmi3CompletedIntegratorStep) X(fmi3SetTime) \
    X(fmi3SetContinuousStates) X(fmi3GetContinuousStateDerivatives) X(fmi3GetEventIndicators)               \
    X(fmi3GetContinuousStates) X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfEventIndicators)        \
    X(fmi3GetNumberOfContinuousStates) X(fmi3EnterStepMode) X(fmi3GetOutputDerivatives)                      \
    X(fmi3ActivateModelPartition)
#define FN_P(name) static name##TYPE *p_##name = NULL;
#define FN_Q(name) static name##TYPE *q_##name = NULL;
INNER_FUNCTIONS(FN_P)
EACH_FUNCTION(FN_Q)
#undef FN_P
#undef FN_Q

static void resolve_core(void *h) {
#define RESOLVE(name) q_##name = (name##TYPE *)dlsym(h, #name);
    EACH_FUNCTION(RESOLVE)
#undef RESOLVE
}

static void bind_library(void *lib) {
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    INNER_FUNCTIONS(LOAD)
#undef LOAD
}

static int load(const char *resources) {
    return load_library("pythonfmu3-export.so", "x86_64-linux", resources, bind_library) && p_fmi3InstantiateCoSimulation != NULL;
}

/* pythonfmu3 logs through this: remember errors, pass the rest on to the host (FMI 3.0 messages are text) */
static void trampoline(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Guard *g = (Guard *)env;
    if (status == fmi3Error || status == fmi3Fatal) g->b.error_logged = 1;
    if (!g->b.host_logging && status == fmi3OK) return;
    if (!g->logger) return;
    int was = g->b.busy;
    g->b.busy = 1;   /* the host's logger must not call back into this instance */
    g->logger(g->env, status, category ? category : "", message ? message : "");
    g->b.busy = was;
}

static void say_base(GuardBase *b, int status, const char *msg) {
    Guard *g = (Guard *)b;
    if (!g->logger) return;
    int was = g->b.busy;
    g->b.busy = 1;
    g->logger(g->env, (fmi3Status)status, "logStatusError", msg);
    g->b.busy = was;
}

#define G ((Guard *)instance)
#define BEGIN(fn, mask)                                                                        \
    if (instance == NULL) return fmi3Error;                                                    \
    if (!allowed(&G->b, (mask), fn)) return fmi3Error;                                         \
    G->b.error_logged = 0;
#define FINISH(fn, call) ((fmi3Status)FORWARDED(&G->b, fn, call))

/* the exchange block (guard_common.h, link_with): hand its address to the adapter */
static int set_link(GuardBase *b, const unsigned int vr[2], const double v[2]) {
    return (int)p_fmi3SetFloat64(((Guard *)b)->inner, vr, 2, v, 2);
}
static void link_block(Guard *g) { link_with(&g->b, set_link); }

/* pythonfmu3 delivers an instance's log queue after any call: a zero-length get, after a direct step */
static int flush_log(GuardBase *b) {
    const fmi3ValueReference none[1] = {0};
    fmi3Float64 unused[1];
    return (int)p_fmi3GetFloat64(((Guard *)b)->inner, none, 0, unused, 0);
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
    return n == 0 || FORWARDED(&g->b, fn, p_fmi3SetFloat64(g->inner, input_vrs(&m), n, v, n)) <= HS_WARNING;
}
#define SYNC(fn, keep_fresh) if (!sync(G, (fn), (keep_fresh))) return fmi3Error;
#define NEED(p, fn, what)                                                                      \
    if ((p) == NULL) { G->b.say(&G->b, HS_ERROR, fn ": " what " is NULL (refused)"); return fmi3Error; }

const char *fmi3GetVersion(void) { return fmi3Version; }

static void destroy(Guard *g) {
    free(g->iname);
    free(g->token);
    free(g->resources);
    free(g);
}

static void attach(Guard *g, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger, fmi3Boolean loggingOn) {
    g->env = env;
    g->logger = logger;
    base_attach(&g->b, loggingOn, say_base);
}

/* free a pooled instance for good: pythonfmu's instance and this layer's record */
static void release(Guard *g) {
    p_fmi3FreeInstance(g->inner);
    destroy(g);
}

static void sweep_pool(void) { POOL_SWEEP(Guard, g_pool, g_pool_size, g_pool_lock, release); }

/* a pooled instance with the same identity, taken out of the pool (the caller resets it); NULL if none */
static Guard *from_pool(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible) {
    pthread_mutex_lock(&g_pool_lock);
    Guard **link = &g_pool, *g = NULL;
    for (; *link; link = &(*link)->next) {
        Guard *c = *link;
        if (c->visible == visible && same(c->name, name) && same(c->token, token) && same(c->resources, resources)) {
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

static fmi3Instance refuse_instantiate(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *why) {
    if (log) log(env, fmi3Error, "logStatusError", why);
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    ROUTE(fmi3InstantiateCoSimulation, (instanceName, instantiationToken, resourcePath, visible, loggingOn, eventModeUsed,
                                        earlyReturnAllowed, requiredIntermediateVariables, nRequiredIntermediateVariables,
                                        instanceEnvironment, logMessage, intermediateUpdate));
    (void)intermediateUpdate;
    if (!name_ok(instanceName))
        return refuse_instantiate(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation: the instance name is NULL or empty");
    if (!instantiationToken)   /* not compared with the build's: an exported copy carries a token of its own */
        return refuse_instantiate(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation: the instantiation token is NULL");
    if (!resourcePath || !*resourcePath)
        return refuse_instantiate(instanceEnvironment, logMessage,
                                  "fmi3InstantiateCoSimulation: resourcePath is NULL or empty (this FMU needs its resources)");
    if (eventModeUsed)
        return refuse_instantiate(instanceEnvironment, logMessage,
                                  "fmi3InstantiateCoSimulation: this FMU has no event mode (hasEventMode is false)");
    /* requiredIntermediateVariables: this FMU never enters Intermediate Update Mode, so none is ever asked for */
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)earlyReturnAllowed;
    if (g_finalized) return NULL;
    if (!load(resourcePath)) return refuse_instantiate(instanceEnvironment, logMessage, g_load_error);
    Guard *g = from_pool(instanceName, instantiationToken, resourcePath, visible);
    if (g) {
        attach(g, instanceEnvironment, logMessage, loggingOn);
        fmi3Status r = p_fmi3Reset(g->inner);
        if (r == fmi3OK && !g->b.error_logged) {
            p_fmi3SetDebugLogging(g->inner, fmi3True, 0, NULL);
            g->next = NULL;
            link_block(g);
            return g;
        }
        if (r != fmi3Fatal) p_fmi3FreeInstance(g->inner);   /* after Fatal pythonfmu3's objects are gone: leak it */
        destroy(g);
    }
    g = (Guard *)calloc(1, sizeof(Guard));
    if (!g) return NULL;
    attach(g, instanceEnvironment, logMessage, loggingOn);
    snprintf(g->name, sizeof(g->name), "%s", instanceName);
    g->iname = copy(instanceName);
    g->token = copy(instantiationToken);
    g->resources = copy(resourcePath);
    g->visible = visible;
    /* logging stays on inside: pythonfmu3 would drop error messages too; this layer filters */
    g->inner = p_fmi3InstantiateCoSimulation(instanceName, instantiationToken, resourcePath, visible, fmi3True,
                                             fmi3False, fmi3False, NULL, 0, g, trampoline, NULL);
    if (g->inner == NULL || !g->token || !g->resources || !g->iname) {
        if (g->inner == NULL)
            refuse_instantiate(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation: pythonfmu3 could not create "
                               "the instance (see the message before); a C host may have loaded a libpython without "
                               "numpy/scipy: set HYDROSERVO_LIBPYTHON");
        destroy(g);
        return NULL;
    }
    link_block(g);
    return g;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    return refuse_instantiate(instanceEnvironment, logMessage, "this FMU is co-simulation only");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return refuse_instantiate(instanceEnvironment, logMessage, "this FMU is co-simulation only");
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!route_self()) { q_fmi3FreeInstance(instance); return; }
    if (instance == NULL || g_finalized) return;
    if (G->b.state == ST_POOLED || G->b.busy) return;   /* freed twice, or from inside its own logger: ignored */
    if (G->b.state == ST_BROKEN) { destroy(G); return; }   /* pythonfmu3 would release its objects twice */
    G->b.state = ST_POOLED;
    G->logger = NULL;   /* the host's callbacks may go away with it: log nothing until reused */
    Guard *g = G, *evicted = NULL;
    int pooled;
    POOL_KEEP(Guard, g, g_pool, g_pool_size, g_pool_lock, pooled, evicted);
    if (evicted) release(evicted);
    if (!pooled) release(G);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ROUTE(fmi3SetDebugLogging, (instance, loggingOn, nCategories, categories));
    BEGIN("fmi3SetDebugLogging", MASK_DEBUG_LOGGING)
    (void)nCategories; (void)categories;
    /* pythonfmu3 filters every message by the categories, errors included: it keeps logging everything */
    G->b.host_logging = loggingOn;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ROUTE(fmi3EnterInitializationMode, (instance, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
    BEGIN("fmi3EnterInitializationMode", MASK_ENTER_INIT)
    SYNC("fmi3EnterInitializationMode", 0)
    fmi3Status s = FINISH("fmi3EnterInitializationMode",
                          p_fmi3EnterInitializationMode(G->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
    if (s > fmi3Warning) return s;
    /* pythonfmu3 drops startTime: hand it to the FMU through its independent variable (value reference 0,
       which hosts may not set), so that an FMU starts at the host's time as the FMI 2.0 edition does */
    if (N_VARS > 0 && VAR_KINDS[0] == VK_INDEPENDENT) {
        const fmi3ValueReference vr0 = 0;
        s = FINISH("fmi3EnterInitializationMode", p_fmi3SetFloat64(G->inner, &vr0, 1, &startTime, 1));
        if (s > fmi3Warning) return s;
    }
    G->b.state = ST_INIT;
    return s;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ROUTE(fmi3ExitInitializationMode, (instance));
    BEGIN("fmi3ExitInitializationMode", MASK_EXIT_INIT)
    SYNC("fmi3ExitInitializationMode", 0)    /* the adapter writes its outputs into the block at the exit */
    fmi3Status s = FINISH("fmi3ExitInitializationMode", p_fmi3ExitInitializationMode(G->inner));
    if (s <= fmi3Warning) G->b.state = ST_STEP;
    return s;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ROUTE(fmi3Terminate, (instance));
    BEGIN("fmi3Terminate", MASK_TERMINATE)
    SYNC("fmi3Terminate", 0)
    fmi3Status s = FINISH("fmi3Terminate", p_fmi3Terminate(G->inner));
    if (s <= fmi3Warning) G->b.state = ST_TERMINATED;
    return s;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ROUTE(fmi3Reset, (instance));
    BEGIN("fmi3Reset", MASK_RESET)
    if (G->b.state == ST_BROKEN) {   /* pythonfmu3's instance is gone: leak it and make a new one */
        fmi3Instance fresh = p_fmi3InstantiateCoSimulation(G->iname, G->token, G->resources, G->visible, fmi3True,
                                                           fmi3False, fmi3False, NULL, 0, G, trampoline, NULL);
        if (fresh == NULL) { G->b.say(&G->b, HS_ERROR, "fmi3Reset: a new instance could not be made (is the extraction folder gone?)"); return fmi3Error; }
        G->inner = fresh;
        G->b.state = ST_INSTANTIATED;
        G->b.inputs_known = 0;
        link_block(G);
        return fmi3OK;
    }
    G->b.state = ST_INSTANTIATED;   /* a failed reset leaves the instance stopped (finish) */
    G->b.inputs_known = 0;
    G->b.linked = 0;                /* inputs set into the block die with the old Python object */
    G->b.direct_fn = G->b.direct_self = NULL;   /* and so does the direct step's: a failed reset must not step it */
    native_forget(&G->b);                       /* and the native step's memory, the adapter's */
    fmi3Status s = FINISH("fmi3Reset", p_fmi3Reset(G->inner));
    if (s <= fmi3Warning) link_block(G);
    return s;
}

static int scalar_counts(Guard *g, size_t nvr, size_t nValues, const char *fn) {
    if (nvr == nValues) return 1;
    sayf(&g->b, HS_ERROR, "%s: nValues differs from nValueReferences (every variable of this FMU is a scalar)%s", fn,
         "; refused");
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    ROUTE(fmi3GetFloat64, (instance, valueReferences, nValueReferences, values, nValues));
    BEGIN("fmi3GetFloat64", MASK_GET_VALUES_FMI3)
    if (!check_real_vrs(&G->b, valueReferences, nValueReferences, 0, "fmi3GetFloat64")) return fmi3Error;
    if (!scalar_counts(G, nValueReferences, nValues, "fmi3GetFloat64")) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    NEED(values, "fmi3GetFloat64", "values")
    if (fast_get(&G->b, valueReferences, nValueReferences, values)) return fmi3OK;
    SYNC("fmi3GetFloat64", 1)
    return FINISH("fmi3GetFloat64", p_fmi3GetFloat64(G->inner, valueReferences, nValueReferences, values, nValues));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    ROUTE(fmi3SetFloat64, (instance, valueReferences, nValueReferences, values, nValues));
    BEGIN("fmi3SetFloat64", MASK_SET_VALUES)
    if (!check_real_vrs(&G->b, valueReferences, nValueReferences, 1, "fmi3SetFloat64")) return fmi3Error;
    if (!scalar_counts(G, nValueReferences, nValues, "fmi3SetFloat64")) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    NEED(values, "fmi3SetFloat64", "values")
    if (fast_set(&G->b, valueReferences, nValueReferences, values)) return fmi3OK;
    SYNC("fmi3SetFloat64", 0)
    unsigned int cvr[N_VARS];
    double cval[N_VARS];
    long m = inputs_changed(&G->b, valueReferences, nValueReferences, values, cvr, cval);
    if (m == 0) return fmi3OK;                       /* the FMU holds these values already */
    if (m > 0) { valueReferences = cvr; values = cval; nValueReferences = nValues = (size_t)m; }
    fmi3Status s = FINISH("fmi3SetFloat64", p_fmi3SetFloat64(G->inner, valueReferences, nValueReferences, values, nValues));
    if (s <= fmi3Warning) inputs_took(&G->b, valueReferences, nValueReferences, values);
    return s;
}

/* typed access of a type this FMU has no variable of: nothing to do for an empty list, else refused */
#define TYPED_GET(name, T, type)                                                               \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, T values[], size_t nValues) { \
        ROUTE(name, (instance, vr, nvr, values, nValues));                                     \
        BEGIN(#name, MASK_GET_VALUES_FMI3)                                                     \
        (void)values; (void)nValues;                                                           \
        return check_no_vrs(&G->b, vr, nvr, type, #name) ? fmi3OK : fmi3Error;                 \
    }
#define TYPED_SET(name, T, type)                                                               \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const T values[], size_t nValues) { \
        ROUTE(name, (instance, vr, nvr, values, nValues));                                     \
        BEGIN(#name, MASK_SET_VALUES)                                                          \
        (void)values; (void)nValues;                                                           \
        return check_no_vrs(&G->b, vr, nvr, type, #name) ? fmi3OK : fmi3Error;                 \
    }
TYPED_GET(fmi3GetFloat32, fmi3Float32, "Float32")
TYPED_GET(fmi3GetInt8, fmi3Int8, "Int8")
TYPED_GET(fmi3GetUInt8, fmi3UInt8, "UInt8")
TYPED_GET(fmi3GetInt16, fmi3Int16, "Int16")
TYPED_GET(fmi3GetUInt16, fmi3UInt16, "UInt16")
TYPED_GET(fmi3GetInt32, fmi3Int32, "Int32")
TYPED_GET(fmi3GetUInt32, fmi3UInt32, "UInt32")
TYPED_GET(fmi3GetInt64, fmi3Int64, "Int64")
TYPED_GET(fmi3GetUInt64, fmi3UInt64, "UInt64")
TYPED_GET(fmi3GetBoolean, fmi3Boolean, "Boolean")
TYPED_GET(fmi3GetString, fmi3String, "String")
TYPED_SET(fmi3SetFloat32, fmi3Float32, "Float32")
TYPED_SET(fmi3SetInt8, fmi3Int8, "Int8")
TYPED_SET(fmi3SetUInt8, fmi3UInt8, "UInt8")
TYPED_SET(fmi3SetInt16, fmi3Int16, "Int16")
TYPED_SET(fmi3SetUInt16, fmi3UInt16, "UInt16")
TYPED_SET(fmi3SetInt32, fmi3Int32, "Int32")
TYPED_SET(fmi3SetUInt32, fmi3UInt32, "UInt32")
TYPED_SET(fmi3SetInt64, fmi3Int64, "Int64")
TYPED_SET(fmi3SetUInt64, fmi3UInt64, "UInt64")
TYPED_SET(fmi3SetBoolean, fmi3Boolean, "Boolean")
TYPED_SET(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    ROUTE(fmi3GetBinary, (instance, vr, nvr, valueSizes, values, nValues));
    BEGIN("fmi3GetBinary", MASK_GET_VALUES_FMI3)
    (void)valueSizes; (void)values; (void)nValues;
    return check_no_vrs(&G->b, vr, nvr, "Binary", "fmi3GetBinary") ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    ROUTE(fmi3SetBinary, (instance, vr, nvr, valueSizes, values, nValues));
    BEGIN("fmi3SetBinary", MASK_SET_VALUES)
    (void)valueSizes; (void)values; (void)nValues;
    return check_no_vrs(&G->b, vr, nvr, "Binary", "fmi3SetBinary") ? fmi3OK : fmi3Error;
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    ROUTE(fmi3GetClock, (instance, vr, nvr, values));
    BEGIN("fmi3GetClock", ST_ALIVE)
    (void)values;
    return check_no_vrs(&G->b, vr, nvr, "Clock", "fmi3GetClock") ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    ROUTE(fmi3SetClock, (instance, vr, nvr, values));
    BEGIN("fmi3SetClock", ST_ALIVE)
    (void)values;
    return check_no_vrs(&G->b, vr, nvr, "Clock", "fmi3SetClock") ? fmi3OK : fmi3Error;
}

/* ---- FMU states ------------------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ROUTE(fmi3GetFMUState, (instance, FMUState));
    BEGIN("fmi3GetFMUState", MASK_GET_STATE)
    NEED(FMUState, "fmi3GetFMUState", "FMUState")
    HState *old = NULL;
    if (*FMUState != NULL) {   /* FMI 3.0: a state returned before, to be overwritten */
        if (!state_known(*FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3GetFMUState: *FMUState is not a state of this FMU"); return fmi3Error; }
        old = (HState *)*FMUState;
    }
    SYNC("fmi3GetFMUState", 1)
    fmi3FMUState inner = NULL;
    fmi3Status r = FINISH("fmi3GetFMUState", p_fmi3GetFMUState(G->inner, &inner));
    if (r > fmi3Warning) return r;
    if (old) {
        fmi3FMUState prev = old->inner;
        old->inner = inner;
        old->mode = G->b.state;
        p_fmi3FreeFMUState(G->inner, &prev);
        return r;
    }
    HState *h = state_new(inner, G->b.state);
    if (!h) { p_fmi3FreeFMUState(G->inner, &inner); return fmi3Error; }
    *FMUState = h;
    return r;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ROUTE(fmi3SetFMUState, (instance, FMUState));
    BEGIN("fmi3SetFMUState", MASK_SET_STATE)
    if (!state_known(FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3SetFMUState: not a state of this FMU (or freed)"); return fmi3Error; }
    HState *h = (HState *)FMUState;
    /* the restore replaces the variables, the clock and the state a pull brings: a failed pull (said, as a
       warning) does not stop it */
    if (!native_pull_at(&G->b, "fmi3SetFMUState", HS_WARNING)) {
        flush_log(&G->b);
        G->b.error_logged = 0;
    }
    SYNC("fmi3SetFMUState", 0)
    G->b.state = h->mode;   /* the state it was taken in; a failed restore leaves the instance stopped */
    G->b.inputs_known = 0;
    return FINISH("fmi3SetFMUState", p_fmi3SetFMUState(G->inner, h->inner));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ROUTE(fmi3FreeFMUState, (instance, FMUState));
    if (instance == NULL) return fmi3Error;
    if (g_finalized) return fmi3OK;                        /* Python is gone: nothing can be released */
    if (G->b.busy || G->b.state == ST_POOLED) return fmi3Error;
    if (FMUState == NULL || *FMUState == NULL) return fmi3OK;   /* nothing to free (FMI 3.0: a no-op) */
    if (!state_known(*FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3FreeFMUState: not a state of this FMU (or freed already)"); return fmi3Error; }
    HState *h = (HState *)*FMUState;
    if (G->b.state != ST_BROKEN) p_fmi3FreeFMUState(G->inner, &h->inner);
    state_forget(h);
    *FMUState = NULL;
    return fmi3OK;
}

static unsigned char *payload_of(Guard *g, HState *h, size_t *n, const char *fn) {
    size_t size = 0;
    if (FORWARDED(&g->b, fn, p_fmi3SerializedFMUStateSize(g->inner, h->inner, &size)) > HS_WARNING) return NULL;
    unsigned char *buf = (unsigned char *)malloc(size ? size : 1);
    if (!buf) return NULL;
    if (FORWARDED(&g->b, fn, p_fmi3SerializeFMUState(g->inner, h->inner, buf, size)) > HS_WARNING) { free(buf); return NULL; }
    *n = size;
    return buf;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ROUTE(fmi3SerializedFMUStateSize, (instance, FMUState, size));
    BEGIN("fmi3SerializedFMUStateSize", MASK_STATE_OBJECT)
    NEED(size, "fmi3SerializedFMUStateSize", "size")
    if (!state_known(FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3SerializedFMUStateSize: not a state of this FMU"); return fmi3Error; }
    size_t n = 0;
    fmi3Status r = FINISH("fmi3SerializedFMUStateSize", p_fmi3SerializedFMUStateSize(G->inner, ((HState *)FMUState)->inner, &n));
    if (r <= fmi3Warning) *size = n + STATE_HEADER;
    return r;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    ROUTE(fmi3SerializeFMUState, (instance, FMUState, serializedState, size));
    BEGIN("fmi3SerializeFMUState", MASK_STATE_OBJECT)
    if (!state_known(FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3SerializeFMUState: not a state of this FMU"); return fmi3Error; }
    NEED(serializedState, "fmi3SerializeFMUState", "serializedState")
    size_t n = 0;
    unsigned char *payload = payload_of(G, (HState *)FMUState, &n, "fmi3SerializeFMUState");
    if (!payload) return fmi3Error;
    if (size < n + STATE_HEADER) {
        free(payload);
        G->b.say(&G->b, HS_ERROR, "fmi3SerializeFMUState: the buffer is smaller than fmi3SerializedFMUStateSize (refused)");
        return fmi3Error;
    }
    header_write(serializedState, ((HState *)FMUState)->mode, payload, n);
    memcpy(serializedState + STATE_HEADER, payload, n);
    free(payload);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ROUTE(fmi3DeserializeFMUState, (instance, serializedState, size, FMUState));
    BEGIN("fmi3DeserializeFMUState", MASK_STATE_OBJECT)
    NEED(FMUState, "fmi3DeserializeFMUState", "FMUState")
    if (*FMUState != NULL && !state_known(*FMUState)) { G->b.say(&G->b, HS_ERROR, "fmi3DeserializeFMUState: *FMUState is not a state of this FMU"); return fmi3Error; }
    int mode = 0;
    size_t n = 0;
    const unsigned char *payload = header_read(serializedState, size, &mode, &n);
    if (!payload) { G->b.say(&G->b, HS_ERROR, "fmi3DeserializeFMUState: the bytes are not a serialised state of this FMU (refused)"); return fmi3Error; }
    fmi3FMUState inner = NULL;
    fmi3Status r = FINISH("fmi3DeserializeFMUState", p_fmi3DeserializeFMUState(G->inner, payload, n, &inner));
    if (r > fmi3Warning) return r;
    if (*FMUState != NULL) {
        HState *h = (HState *)*FMUState;
        fmi3FMUState prev = h->inner;
        h->inner = inner;
        h->mode = mode;
        p_fmi3FreeFMUState(G->inner, &prev);
        return r;
    }
    HState *h = state_new(inner, mode);
    if (!h) { p_fmi3FreeFMUState(G->inner, &inner); return fmi3Error; }
    *FMUState = h;
    return r;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ROUTE(fmi3DoStep, (instance, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint,
                       eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime));
    BEGIN("fmi3DoStep", MASK_DO_STEP)
    NEED(eventHandlingNeeded, "fmi3DoStep", "eventHandlingNeeded")
    NEED(terminateSimulation, "fmi3DoStep", "terminateSimulation")
    NEED(earlyReturn, "fmi3DoStep", "earlyReturn")
    NEED(lastSuccessfulTime, "fmi3DoStep", "lastSuccessfulTime")
    if (!G->b.inputs_known) {   /* after an instantiation, reset or restore: what the FMU holds now */
        size_t n;
        const unsigned int *vrs = input_vrs(&n);
        double held[N_VARS];
        if (n > 0 && FINISH("fmi3DoStep", p_fmi3GetFloat64(G->inner, vrs, n, held, n)) > fmi3Warning) return fmi3Error;
        for (size_t i = 0; i < n; i++) G->b.value[vrs[i]] = held[i];
        G->b.inputs_known = 1;
    }
    if (!inputs_finite(&G->b, G->iname, currentCommunicationPoint)) {
        G->b.busy = 1;
        *lastSuccessfulTime = currentCommunicationPoint;
        *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
        return (fmi3Status)finish(&G->b, HS_ERROR, "fmi3DoStep");
    }
    G->b.value[N_VARS + XW_FRESH] = 0.0;    /* the adapter sets it again with the step's outputs */
    if (G->b.direct_fn) {                   /* the direct step (guard_common.h) */
        int s = direct_run(&G->b, currentCommunicationPoint, communicationStepSize, flush_log, "fmi3DoStep");
        /* as pythonfmu3: the end of the step if it succeeded, else its start; no events, no early return */
        *lastSuccessfulTime = s == HS_OK ? currentCommunicationPoint + communicationStepSize : currentCommunicationPoint;
        *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
        return (fmi3Status)finish(&G->b, s, "fmi3DoStep");
    }
    return FINISH("fmi3DoStep", p_fmi3DoStep(G->inner, currentCommunicationPoint, communicationStepSize,
                                            noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation,
                                            earlyReturn, lastSuccessfulTime));
}

/* ---- what a co-simulation instance of this FMU does not support: fmi3Error, the instance unchanged ----- */
#define UNSUPPORTED(name, params, args, why)                                                   \
    fmi3Status name params {                                                                   \
        ROUTE(name, args);                                                                     \
        if (instance != NULL && allowed(&G->b, ST_ANY, #name)) G->b.say(&G->b, HS_ERROR, #name " is not supported by this FMU (" why "); refused"); \
        return fmi3Error;                                                                      \
    }
#define ME "Model Exchange: this FMU is co-simulation only"
UNSUPPORTED(fmi3EnterEventMode, (fmi3Instance instance), (instance), "no event mode")
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t *nDependencies), (instance, valueReference, nDependencies), "providesPerElementDependencies is false")
UNSUPPORTED(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies), (instance, dependent, elementIndicesOfDependent, independents, elementIndicesOfIndependents, dependencyKinds, nDependencies), "providesPerElementDependencies is false")
UNSUPPORTED(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity), "providesDirectionalDerivatives is false")
UNSUPPORTED(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity), "providesAdjointDerivatives is false")
UNSUPPORTED(fmi3EnterConfigurationMode, (fmi3Instance instance), (instance), "no structural parameters")
UNSUPPORTED(fmi3ExitConfigurationMode, (fmi3Instance instance), (instance), "no structural parameters")
UNSUPPORTED(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]), (instance, valueReferences, nValueReferences, intervals, qualifiers), "no clocks")
UNSUPPORTED(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]), (instance, valueReferences, nValueReferences, counters, resolutions, qualifiers), "no clocks")
UNSUPPORTED(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]), (instance, valueReferences, nValueReferences, shifts), "no clocks")
UNSUPPORTED(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions), "no clocks")
UNSUPPORTED(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]), (instance, valueReferences, nValueReferences, intervals), "no clocks")
UNSUPPORTED(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions), "no clocks")
UNSUPPORTED(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]), (instance, valueReferences, nValueReferences, shifts), "no clocks")
UNSUPPORTED(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), (instance, valueReferences, nValueReferences, counters, resolutions), "no clocks")
UNSUPPORTED(fmi3EvaluateDiscreteStates, (fmi3Instance instance), (instance), "no event mode")
UNSUPPORTED(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate, fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged, fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime), (instance, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime), "no event mode")
UNSUPPORTED(fmi3EnterContinuousTimeMode, (fmi3Instance instance), (instance), ME)
UNSUPPORTED(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation), (instance, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation), ME)
UNSUPPORTED(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), (instance, time), ME)
UNSUPPORTED(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates), (instance, continuousStates, nContinuousStates), ME)
UNSUPPORTED(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates), (instance, derivatives, nContinuousStates), ME)
UNSUPPORTED(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators), (instance, eventIndicators, nEventIndicators), ME)
UNSUPPORTED(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates), (instance, continuousStates, nContinuousStates), ME)
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates), (instance, nominals, nContinuousStates), ME)
UNSUPPORTED(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t *nEventIndicators), (instance, nEventIndicators), ME)
UNSUPPORTED(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t *nContinuousStates), (instance, nContinuousStates), ME)
UNSUPPORTED(fmi3EnterStepMode, (fmi3Instance instance), (instance), "no event mode: the instance is in step mode after initialisation")
UNSUPPORTED(fmi3GetOutputDerivatives, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues), (instance, valueReferences, nValueReferences, orders, values, nValues), "maxOutputDerivativeOrder is 0")
UNSUPPORTED(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime), (instance, clockReference, activationTime), "Scheduled Execution")
