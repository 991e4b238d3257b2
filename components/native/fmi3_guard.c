/*
 * fmi3_guard.c -- a thin FMI 3.0 co-simulation layer in front of pythonfmu3's library.
 *
 * pythonfmu3 0.3.4 behaves as pythonfmu 0.7 does (measured, see README "FMI 3.0 editions"):
 * a Python exception makes the call return fmi3Fatal after pythonfmu3 released the instance's Python
 * objects, which it uses again on the next call and releases again in fmi3FreeInstance: the host
 * process then crashes (a segmentation fault after a failed fmi3DoStep and fmi3FreeInstance).  It also
 * ignores what exit_initialization_mode and the setters return, so an error cannot be reported there
 * without an exception.  This layer, built by build_fmus.py as binaries/x86_64-linux/<id>.so with
 * pythonfmu3's library next to it as pythonfmu3-export.so, forwards every call and
 *   - reports a failed call as fmi3Error: pythonfmu3 returned fmi3Error or fmi3Fatal, or the FMU logged
 *     an fmi3Error message during the call (the project's adapters report bad input that way, without an
 *     exception, so Python stays intact and the instance can still be reset, restored or freed);
 *   - after a failure answers every call with fmi3Error without forwarding it, except fmi3Reset,
 *     fmi3SetFMUState, fmi3FreeFMUState and fmi3FreeInstance; after an fmi3Fatal from pythonfmu3 it
 *     frees only its own record (the broken Python instance is leaked, a few kB);
 *   - releases pythonfmu3's process-wide Python state once at exit, before its library's own destructors;
 *   - makes libpython's symbols global when the host has not loaded Python itself (a C program);
 *   - keeps freed instances in a small pool and hands them out again, reset, to the next instantiation
 *     with the same name, token, resource path and visibility (each pythonfmu3 instantiation otherwise
 *     leaves about 0.8 kB behind), so a host that instantiates and frees in a loop does not grow.
 * The functions without a special rule are one FORWARD line each (or REFUSE, for what pythonfmu3 does not
 * implement), for every function of the standard's fmi3FunctionTypes.h, in its order.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "guard_common.h"

enum { OK = 0, FAILED = 1, BROKEN = 2 };

typedef struct Guard {
    fmi3Instance inner;
    int failed;                          /* OK; FAILED: an error was reported, Python is intact; BROKEN: fmi3Fatal */
    int error_logged;                    /* the FMU logged an error during the current call */
    int host_logging;                    /* the host's loggingOn: pythonfmu3 always logs to us, we filter */
    fmi3InstanceEnvironment env;         /* the host's */
    fmi3LogMessageCallback logger;       /* the host's */
    char name[256];
    char *token, *resources;             /* what a pooled instance is matched on */
    fmi3Boolean visible;
    struct Guard *next;                  /* in the pool */
} Guard;

static Guard *g_pool = NULL;
static int g_pool_size = 0;
static pthread_mutex_t g_pool_lock = PTHREAD_MUTEX_INITIALIZER;

static void *g_lib = NULL;
static void (*p_finalize)(void) = NULL;
static void release_pythonfmu_state(void) {
    if (p_finalize) p_finalize();
}

#define FN(name) static name##TYPE *p_##name = NULL;
#define EACH_FUNCTION(X)                                                                                      \
    X(fmi3SetDebugLogging) X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3EnterEventMode) X(fmi3Terminate) X(fmi3Reset) X(fmi3GetFloat32)      \
    X(fmi3GetFloat64) X(fmi3GetInt8) X(fmi3GetUInt8) X(fmi3GetInt16) X(fmi3GetUInt16) X(fmi3GetInt32)        \
    X(fmi3GetUInt32) X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean) X(fmi3GetString) X(fmi3GetBinary)    \
    X(fmi3GetClock) X(fmi3SetFloat32) X(fmi3SetFloat64) X(fmi3SetInt8) X(fmi3SetUInt8) X(fmi3SetInt16)       \
    X(fmi3SetUInt16) X(fmi3SetInt32) X(fmi3SetUInt32) X(fmi3SetInt64) X(fmi3SetUInt64) X(fmi3SetBoolean)     \
    X(fmi3SetString) X(fmi3SetBinary) X(fmi3SetClock) X(fmi3GetNumberOfVariableDependencies)                \
    X(fmi3GetVariableDependencies) X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState)                \
    X(fmi3SerializedFMUStateSize) X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState)                        \
    X(fmi3GetDirectionalDerivative) X(fmi3GetAdjointDerivative) X(fmi3EnterConfigurationMode)                \
    X(fmi3ExitConfigurationMode) X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) X(fmi3GetShiftDecimal) \
    X(fmi3GetShiftFraction) X(fmi3SetIntervalDecimal) X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal)      \
    X(fmi3SetShiftFraction) X(fmi3EvaluateDiscreteStates) X(fmi3UpdateDiscreteStates)                        \
    X(fmi3EnterContinuousTimeMode) X(fmi3CompletedIntegratorStep) X(fmi3SetTime) X(fmi3SetContinuousStates)  \
    X(fmi3GetContinuousStateDerivatives) X(fmi3GetEventIndicators) X(fmi3GetContinuousStates)                \
    X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfEventIndicators) X(fmi3GetNumberOfContinuousStates) \
    X(fmi3EnterStepMode) X(fmi3GetOutputDerivatives) X(fmi3DoStep) X(fmi3ActivateModelPartition)
EACH_FUNCTION(FN)
#undef FN

static pthread_once_t g_load_once = PTHREAD_ONCE_INIT;

static void load_once(void) {
    void *lib = open_beside_guard((void *)&load_once, "pythonfmu3-export.so");
    if (!lib) return;
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    EACH_FUNCTION(LOAD)
#undef LOAD
    p_finalize = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    atexit(release_pythonfmu_state);
    g_lib = lib;
}

/* once per process, also when a host instantiates from several threads at the same time */
static int load(void) {
    pthread_once(&g_load_once, load_once);
    return g_lib != NULL && p_fmi3InstantiateCoSimulation != NULL;
}

/* pythonfmu3 logs through this: remember errors, pass the rest on to the host */
static void trampoline(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Guard *g = (Guard *)env;
    if (status == fmi3Error || status == fmi3Fatal) g->error_logged = 1;
    if (!g->host_logging && status == fmi3OK) return;
    if (g->logger) g->logger(g->env, status, category, message);
}

static void say(Guard *g, fmi3Status status, const char *msg) {
    if (g->logger) g->logger(g->env, status, "logStatusError", msg);
}

static fmi3Status map(Guard *g, fmi3Status s, const char *fn) {
    if (s == fmi3Fatal || s == fmi3Error || g->error_logged) {
        int was = g->failed;
        g->failed = (s == fmi3Fatal || was == BROKEN) ? BROKEN : FAILED;
        if (was == OK) {
            char msg[320];
            snprintf(msg, sizeof(msg), "%s failed; this instance is stopped (free it, reset it or restore a state)", fn);
            say(g, fmi3Error, msg);
        }
        return fmi3Error;
    }
    return s;
}

#define G ((Guard *)instance)
#define GUARD(fn)                                                                              \
    if (instance == NULL) return fmi3Error;                                                    \
    if (G->failed) { say(G, fmi3Error, fn ": instance is stopped after an error"); return fmi3Error; } \
    G->error_logged = 0;
#define GUARD_RECOVER(fn)                                                                      \
    if (instance == NULL) return fmi3Error;                                                    \
    if (G->failed == BROKEN) { say(G, fmi3Error, fn ": instance is broken after a fatal error"); return fmi3Error; } \
    G->error_logged = 0;
#define FORWARD(name, params, args) \
    fmi3Status name params { GUARD(#name) return map(G, p_##name args, #name); }

const char *fmi3GetVersion(void) { return fmi3Version; }

static void destroy(Guard *g) {
    free(g->token);
    free(g->resources);
    free(g);
}

static void attach(Guard *g, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger, fmi3Boolean loggingOn) {
    g->env = env;
    g->logger = logger;
    g->host_logging = loggingOn;
    g->failed = OK;
    g->error_logged = 0;
}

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
    return g;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)intermediateUpdate;
    if (!load()) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "cannot load pythonfmu3-export.so (is libpython available? see README)");
        return NULL;
    }
    Guard *g = from_pool(instanceName, instantiationToken, resourcePath, visible);
    if (g) {
        attach(g, instanceEnvironment, logMessage, loggingOn);
        if (p_fmi3Reset(g->inner) == fmi3OK && !g->error_logged) {
            p_fmi3SetDebugLogging(g->inner, fmi3True, 0, NULL);   /* whatever the last host asked for */
            g->next = NULL;
            return g;
        }
        destroy(g);   /* a reset that fails leaves pythonfmu3's instance unusable: leak it, make a new one */
    }
    g = (Guard *)calloc(1, sizeof(Guard));
    if (!g) return NULL;
    attach(g, instanceEnvironment, logMessage, loggingOn);
    strncpy(g->name, instanceName ? instanceName : "", sizeof(g->name) - 1);
    g->token = copy(instantiationToken);
    g->resources = copy(resourcePath);
    g->visible = visible;
    /* logging stays on inside: pythonfmu3 would drop error messages too; this layer filters */
    g->inner = p_fmi3InstantiateCoSimulation(instanceName, instantiationToken, resourcePath, visible, fmi3True,
                                             eventModeUsed, earlyReturnAllowed, requiredIntermediateVariables,
                                             nRequiredIntermediateVariables, g, trampoline, NULL);
    if (g->inner == NULL || !g->token || !g->resources) { destroy(g); return NULL; }
    return g;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU is co-simulation only");
    return NULL;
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
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU is co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (instance == NULL) return;
    if (G->failed == BROKEN) { destroy(G); return; }   /* pythonfmu3 would release its objects twice */
    G->logger = NULL;   /* the host's callbacks may go away with it: log nothing until reused */
    Guard *g = G, *evicted = NULL;
    int pooled;
    POOL_KEEP(Guard, g, g_pool, g_pool_size, g_pool_lock, pooled, evicted);
    if (evicted) {
        p_fmi3FreeInstance(evicted->inner);
        destroy(evicted);
    }
    if (!pooled) {
        p_fmi3FreeInstance(G->inner);
        destroy(G);
    }
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    GUARD("fmi3SetDebugLogging")
    (void)nCategories; (void)categories;
    /* pythonfmu3 filters every message by the categories, errors included, and this layer sees an
       adapter's error only in the log: pythonfmu3 keeps logging everything, the host's switch filters here */
    G->host_logging = loggingOn;
    return map(G, p_fmi3SetDebugLogging(G->inner, fmi3True, 0, NULL), "fmi3SetDebugLogging");
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    GUARD_RECOVER("fmi3Reset")
    int was = G->failed;
    G->failed = OK;
    fmi3Status s = map(G, p_fmi3Reset(G->inner), "fmi3Reset");
    if (s != fmi3OK && s != fmi3Warning && was && G->failed != BROKEN) G->failed = was;   /* fatal sticks */
    return s;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    GUARD_RECOVER("fmi3SetFMUState")
    int was = G->failed;
    G->failed = OK;
    fmi3Status s = map(G, p_fmi3SetFMUState(G->inner, FMUState), "fmi3SetFMUState");
    if (s != fmi3OK && s != fmi3Warning && was && G->failed != BROKEN) G->failed = was;   /* fatal sticks */
    return s;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    GUARD_RECOVER("fmi3FreeFMUState")
    if (FMUState == NULL || *FMUState == NULL) return fmi3OK;   /* nothing to free (FMI 3.0: a no-op) */
    fmi3Status s = p_fmi3FreeFMUState(G->inner, FMUState) == fmi3OK ? fmi3OK : fmi3Error;
    *FMUState = NULL;                                          /* a second free is then harmless */
    return s;
}

/* FMI 3.0 lets the host pass a state to be overwritten; pythonfmu3 would make a new one and lose the old */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    GUARD("fmi3GetFMUState")
    if (FMUState == NULL) { say(G, fmi3Error, "fmi3GetFMUState: FMUState is NULL"); return fmi3Error; }
    if (*FMUState != NULL) { p_fmi3FreeFMUState(G->inner, FMUState); *FMUState = NULL; }
    return map(G, p_fmi3GetFMUState(G->inner, FMUState), "fmi3GetFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    GUARD("fmi3DeserializeFMUState")
    if (FMUState == NULL) { say(G, fmi3Error, "fmi3DeserializeFMUState: FMUState is NULL"); return fmi3Error; }
    if (*FMUState != NULL) { p_fmi3FreeFMUState(G->inner, FMUState); *FMUState = NULL; }
    return map(G, p_fmi3DeserializeFMUState(G->inner, serializedState, size, FMUState), "fmi3DeserializeFMUState");
}

/* pythonfmu3 copies ``size`` bytes whatever the state's own length: ask for that length first */
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    GUARD("fmi3SerializeFMUState")
    size_t needed = 0;
    fmi3Status s = map(G, p_fmi3SerializedFMUStateSize(G->inner, FMUState, &needed), "fmi3SerializedFMUStateSize");
    if (s > fmi3Warning) return s;
    if (size < needed) { say(G, fmi3Error, "fmi3SerializeFMUState: buffer smaller than fmi3SerializedFMUStateSize"); return fmi3Error; }
    return map(G, p_fmi3SerializeFMUState(G->inner, FMUState, serializedState, needed), "fmi3SerializeFMUState");
}

/* what pythonfmu3 0.3.4 leaves unimplemented throws a C++ exception through its C interface, which aborts
   the host: answered here with fmi3Error (the instance stays usable) */
#define REFUSE(name, params)                                                                   \
    fmi3Status name params {                                                                   \
        if (instance != NULL) say(G, fmi3Error, #name " is not supported by this FMU");        \
        return fmi3Error;                                                                      \
    }

FORWARD(fmi3EnterInitializationMode, (fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime), (G->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FORWARD(fmi3ExitInitializationMode, (fmi3Instance instance), (G->inner))
FORWARD(fmi3EnterEventMode, (fmi3Instance instance), (G->inner))
FORWARD(fmi3Terminate, (fmi3Instance instance), (G->inner))
REFUSE(fmi3GetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues))
FORWARD(fmi3GetFloat64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3GetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues))
REFUSE(fmi3GetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues))
REFUSE(fmi3GetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues))
REFUSE(fmi3GetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues))
FORWARD(fmi3GetInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int32 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3GetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues))
FORWARD(fmi3GetInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetUInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetBoolean, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Boolean values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetString, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3GetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues))
REFUSE(fmi3GetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]))
REFUSE(fmi3SetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues))
FORWARD(fmi3SetFloat64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3SetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues))
REFUSE(fmi3SetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues))
REFUSE(fmi3SetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues))
REFUSE(fmi3SetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues))
FORWARD(fmi3SetInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3SetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues))
FORWARD(fmi3SetInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetUInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetBoolean, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Boolean values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetString, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues), (G->inner, valueReferences, nValueReferences, values, nValues))
REFUSE(fmi3SetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues))
REFUSE(fmi3SetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]))
REFUSE(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies))
REFUSE(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies))
FORWARD(fmi3SerializedFMUStateSize, (fmi3Instance instance, fmi3FMUState FMUState, size_t* size), (G->inner, FMUState, size))
FORWARD(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), (G->inner, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity))
REFUSE(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity))
FORWARD(fmi3EnterConfigurationMode, (fmi3Instance instance), (G->inner))
FORWARD(fmi3ExitConfigurationMode, (fmi3Instance instance), (G->inner))
REFUSE(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]))
REFUSE(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]))
REFUSE(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]))
REFUSE(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]))
REFUSE(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]))
REFUSE(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]))
REFUSE(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]))
REFUSE(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]))
REFUSE(fmi3EvaluateDiscreteStates, (fmi3Instance instance))
FORWARD(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime), (G->inner, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime))
FORWARD(fmi3EnterContinuousTimeMode, (fmi3Instance instance), (G->inner))
FORWARD(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation), (G->inner, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation))
FORWARD(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), (G->inner, time))
FORWARD(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates), (G->inner, continuousStates, nContinuousStates))
FORWARD(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates), (G->inner, derivatives, nContinuousStates))
FORWARD(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators), (G->inner, eventIndicators, nEventIndicators))
FORWARD(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates), (G->inner, continuousStates, nContinuousStates))
FORWARD(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates), (G->inner, nominals, nContinuousStates))
FORWARD(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t* nEventIndicators), (G->inner, nEventIndicators))
FORWARD(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t* nContinuousStates), (G->inner, nContinuousStates))
FORWARD(fmi3EnterStepMode, (fmi3Instance instance), (G->inner))
FORWARD(fmi3GetOutputDerivatives, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues), (G->inner, valueReferences, nValueReferences, orders, values, nValues))
FORWARD(fmi3DoStep, (fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime), (G->inner, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime))
REFUSE(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime))
