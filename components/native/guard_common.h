/*
 * guard_common.h -- what fmi2_guard.c and fmi3_guard.c share:
 *   - the one table of which call is allowed in which state (after the FMI 2.0 and FMI 3.0 co-simulation
 *     state machines, as the Modelica Association's Reference-FMUs encode them with state masks), the
 *     state transitions and the mapping of what pythonfmu(3) returns;
 *   - the checks of value references against the FMU's own variable table (compiled in per FMU by
 *     build_fmus.py: HS_VAR_KINDS), so that a bad value reference or a variable that may not be set now is
 *     refused in C and never reaches Python;
 *   - FMU-state handles owned by the guard (a registry, a header on serialised states);
 *   - one process-wide "core" per guard build: the first copy of a guard build that a process loads
 *     serves every later copy of the same build (found by its SONAME, HS_SONAME), so a host that loads
 *     the FMU from a new folder each time maps that copy only while it uses it, and pythonfmu's library once;
 *   - the instance-pool limit, loading libpython for hosts that are not Python, string helpers.
 * Included by both (each is compiled per FMU by build_fmus.py with -include of its variables header).
 *
 * Statuses: FMI 2.0 and FMI 3.0 number OK, Warning, Discard, Error, Fatal alike (0..4): HS_OK ... HS_FATAL.
 */
#ifndef HYDROSERVO_GUARD_COMMON_H
#define HYDROSERVO_GUARD_COMMON_H

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#ifndef HS_SONAME
#error "build_fmus.py defines HS_SONAME (and the variables header) for each guard it compiles"
#endif

enum { HS_OK = 0, HS_WARNING = 1, HS_DISCARD = 2, HS_ERROR = 3, HS_FATAL = 4 };

/* ---- states and the one table of allowed calls ------------------------------------------------------ */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,        /* initialisation mode */
    ST_STEP = 1 << 2,        /* FMI 2.0 stepComplete / FMI 3.0 Step Mode */
    ST_TERMINATED = 1 << 3,
    ST_FAILED = 1 << 4,      /* a call failed (fmi2Error/fmi3Error); Python is intact */
    ST_BROKEN = 1 << 5,      /* pythonfmu(3) returned Fatal: its Python objects are released, forward nothing */
    ST_POOLED = 1 << 6       /* freed by the host, kept for reuse: every call on the stale handle is refused */
};
#define ST_ALIVE (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_FAILED)
#define ST_ANY (ST_ALIVE | ST_BROKEN)

/* Which call is allowed where.  Decision on getters after an error: allowed (FMI 2.0 lists fmi2Get* in
   its "error" state "for debugging"; FMI 3.0 lets an importer read values after fmi3Error for diagnostics);
   the values are those the instance had when it stopped.  A call outside its states, or with bad
   arguments, is refused with Error and changes nothing: the instance goes on where it was. */
#define MASK_DEBUG_LOGGING ST_ANY
#define MASK_SETUP_EXPERIMENT ST_INSTANTIATED
#define MASK_ENTER_INIT ST_INSTANTIATED
#define MASK_EXIT_INIT ST_INIT
#define MASK_TERMINATE ST_STEP
#define MASK_RESET ST_ANY          /* a broken instance is replaced by a new one (see the guards' Reset) */
#define MASK_GET_VALUES_FMI2 (ST_INIT | ST_STEP | ST_TERMINATED | ST_FAILED)
#define MASK_GET_VALUES_FMI3 (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_FAILED)
#define MASK_SET_VALUES (ST_INSTANTIATED | ST_INIT | ST_STEP)   /* per variable: see var_settable */
#define MASK_GET_STATE ST_ALIVE     /* FMI 2.0 allows it in the error state too (a restore then stops it again) */
#define MASK_SET_STATE ST_ALIVE
#define MASK_STATE_OBJECT ST_ALIVE                              /* free, size, serialise, deserialise */
#define MASK_DO_STEP ST_STEP
#define MASK_STEP_STATUS (ST_STEP | ST_TERMINATED)

static const char *state_name(int s) {
    switch (s) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initialization mode";
    case ST_STEP: return "step mode";
    case ST_TERMINATED: return "terminated";
    case ST_FAILED: return "error (stopped after a failed call)";
    case ST_POOLED: return "freed";
    default: return "broken (after a fatal error)";
    }
}

/* ---- the FMU's variables (HS_VAR_KINDS from build_fmus.py: one entry per value reference) ----------- */
enum { VK_NONE = 0, VK_PARAMETER = 1, VK_INPUT = 2, VK_OUTPUT = 3, VK_INDEPENDENT = 4, VK_LOCAL = 5 };
static const unsigned char VAR_KINDS[] = HS_VAR_KINDS;
#define N_VARS (sizeof(VAR_KINDS) / sizeof(VAR_KINDS[0]))
/* each variable's name and unit by value reference (HS_VAR_NAMES, HS_VAR_UNITS), for the guard's messages */
static const char *const VAR_NAMES[] = HS_VAR_NAMES;
static const char *const VAR_UNITS[] = HS_VAR_UNITS;


/* ---- what both guards' instance records start with ------------------------------------------------- */
/* the exchange block's control words after its values: inputs written that the adapter has not taken, the
   outputs of the adapter's last step are in the block, the adapter's acknowledgement of the link call */
enum { XW_PENDING = 0, XW_FRESH = 1, XW_ACK = 2, XW_STEP_FN = 3, XW_SELF = 4, XW_NATIVE_FN = 5, XW_NATIVE_MEM = 6,
       XW_PULL_FN = 7, XW_WORDS = 8 };
typedef struct GuardBase {
    int state;            /* one ST_ bit */
    int busy;             /* inside a call into pythonfmu(3) or the host's logger: a nested call is refused */
    int error_logged;     /* the FMU logged an error during the current call */
    int host_logging;     /* the host's loggingOn: pythonfmu(3) always logs to us, we filter */
    void (*say)(struct GuardBase *, int status, const char *msg);   /* to the host's logger, if any */
    /* the exchange block, indexed by value reference, then XW_WORDS control words (see "the exchange block"
       below).  Its inputs are those the FMU's Python holds or takes at its next step (``inputs_known``: read
       from it at the first step after an instantiation, reset or state restore, then kept by every set):
       checked for finite values at each step here, and a set of values it holds already is not forwarded.
       Its outputs are those Python wrote at the end of its last step (``XW_FRESH``). */
    int inputs_known;
    int linked;           /* the adapter took the block's address (HS_LINK_VR) and acknowledged it */
    /* the direct step (see "the direct step" below): the adapter's step function and instance (borrowed
       Python objects), whether the last step was direct, and the end of the last successful direct step */
    void *direct_fn, *direct_self;
    int direct_used;
    double last_time;
    /* the native step (see "the native step" below): the adapter's compiled step and its memory (owned by the
       adapter), the Python function that brings the adapter up to date after native steps, and whether it must */
    int (*native_fn)(double *mem, double *block, double t, double h);
    double *native_mem;
    void *pull_fn;
    int py_stale;
    double value[N_VARS + XW_WORDS];
} GuardBase;

/* the native step's objects belong to the adapter's Python object: forgotten with it (a reset, a fatal error) */
static void native_forget(GuardBase *b) {
    b->native_fn = NULL;
    b->native_mem = NULL;
    b->pull_fn = NULL;
    b->py_stale = 0;
}

static void sayf(GuardBase *b, int status, const char *fmt, const char *a, const char *c) {
    char msg[512];
    snprintf(msg, sizeof(msg), fmt, a ? a : "", c ? c : "");
    b->say(b, status, msg);
}

/* set by the guard's exit handler once Python is finalised: from then on every call is refused */
static int g_finalized = 0;

/* the call ``fn`` is allowed in the current state; if not, say why (the caller returns Error).  A call made
   from inside the host's logger or while pythonfmu(3) is busy with this instance (a host logger that calls
   back into the FMU) is refused without a message: a message would call the logger again. */
static int allowed(GuardBase *b, int mask, const char *fn) {
    if (g_finalized || b->busy) return 0;
    if (b->state & mask) return 1;
    sayf(b, HS_ERROR, "%s is not allowed in state %s (refused; the instance is unchanged)", fn, state_name(b->state));
    return 0;
}

/* what a forwarded call returned: Fatal breaks the instance, an Error (returned or logged) stops it.
   ``b->busy`` was set for the call (FORWARDED) and is cleared here. */
static int finish(GuardBase *b, int s, const char *fn) {
    b->busy = 0;
    if (s == HS_FATAL || s == HS_ERROR || b->error_logged) {
        int was = b->state;
        b->state = (s == HS_FATAL || was == ST_BROKEN) ? ST_BROKEN : ST_FAILED;
        if (b->state == ST_BROKEN) {            /* pythonfmu released the object */
            b->direct_fn = b->direct_self = NULL;
            native_forget(b);
        }
        if (was != ST_FAILED && was != ST_BROKEN)
            sayf(b, HS_ERROR, b->state == ST_BROKEN ? "%s failed fatally; this instance is stopped (free it or reset it)"
                                                   : "%s failed; this instance is stopped (free it, reset it or restore a state)",
                 fn, NULL);
        return HS_ERROR;
    }
    return s;
}
/* forward ``call`` to pythonfmu(3) with the instance marked busy; the status as ``finish`` maps it */
#define FORWARDED(b, fn, call) ((b)->busy = 1, finish((b), (int)(call), (fn)))

static int var_settable(int kind, int state) {
    if (kind == VK_PARAMETER) return (state & (ST_INSTANTIATED | ST_INIT)) != 0;   /* fixed parameters */
    if (kind == VK_INPUT) return (state & (ST_INSTANTIATED | ST_INIT | ST_STEP)) != 0;
    return 0;   /* outputs and the independent variable are never set */
}

/* every value reference names a Float64/Real variable (and may be set now, for a setter) */
static int check_real_vrs(GuardBase *b, const unsigned int vr[], size_t nvr, int set, const char *fn) {
    char num[32], why[96];
    if (nvr > 0 && vr == NULL) { sayf(b, HS_ERROR, "%s: the value-reference array is NULL", fn, NULL); return 0; }
    for (size_t i = 0; i < nvr; i++) {
        unsigned int r = vr[i];
        if (r >= N_VARS || VAR_KINDS[r] == VK_NONE) {
            snprintf(num, sizeof(num), "%u", r);
            sayf(b, HS_ERROR, "%s: value reference %s is not a variable of this FMU (refused)", fn, num);
            return 0;
        }
        if (set && !var_settable(VAR_KINDS[r], b->state)) {
            static const char *kinds[] = {"", "a fixed parameter", "an input", "an output", "the independent variable",
                                          "a calculated variable"};
            snprintf(why, sizeof(why), "%u (%s) may not be set in state %s", r, kinds[VAR_KINDS[r]], state_name(b->state));
            sayf(b, HS_ERROR, "%s: value reference %s (refused)", fn, why);
            return 0;
        }
    }
    return 1;
}

/* every variable of the project's FMUs is Real/Float64: a typed call of another type names none */
static int check_no_vrs(GuardBase *b, const unsigned int vr[], size_t nvr, const char *type, const char *fn) {
    (void)vr;
    if (nvr == 0) return 1;
    sayf(b, HS_ERROR, "%s: this FMU has no %s variables (refused)", fn, type);
    return 0;
}

/* ---- FMU states: handles owned by the guard ----------------------------------------------------------- */
#define STATE_MAGIC 0x48535631u   /* "HSV1" */
typedef struct HState {
    unsigned int magic;
    void *inner;          /* pythonfmu(3)'s state (a Python object) */
    int mode;             /* the guard state it was taken in */
    struct HState *next;  /* in the registry */
} HState;
static HState *g_states = NULL;
static pthread_mutex_t g_states_lock = PTHREAD_MUTEX_INITIALIZER;

static HState *state_new(void *inner, int mode) {
    HState *s = (HState *)calloc(1, sizeof(HState));
    if (!s) return NULL;
    s->magic = STATE_MAGIC;
    s->inner = inner;
    s->mode = mode;
    pthread_mutex_lock(&g_states_lock);
    s->next = g_states;
    g_states = s;
    pthread_mutex_unlock(&g_states_lock);
    return s;
}

/* a state this guard handed out and has not freed (a stale or foreign pointer is never dereferenced) */
static int state_known(const void *p) {
    if (p == NULL) return 0;
    pthread_mutex_lock(&g_states_lock);
    HState *s = g_states;
    while (s && (const void *)s != p) s = s->next;
    pthread_mutex_unlock(&g_states_lock);
    return s != NULL;
}

static void state_forget(HState *p) {
    pthread_mutex_lock(&g_states_lock);
    for (HState **l = &g_states; *l; l = &(*l)->next) {
        if (*l == p) { *l = p->next; break; }
    }
    pthread_mutex_unlock(&g_states_lock);
    p->magic = 0;
    free(p);
}

/* serialised states: "HSV1", the mode, the build (hash of HS_SONAME: a state of another FMU or build is
   refused here), the payload's length and FNV-1a hash, then pythonfmu's bytes */
#define STATE_HEADER 32
static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) { h ^= p[i]; h *= 1099511628211ull; }
    return h;
}
static void put64(unsigned char *p, uint64_t v) { for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i)); }
static uint64_t get64(const unsigned char *p) {
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v |= (uint64_t)p[i] << (8 * i);
    return v;
}
static uint64_t build_id(void) { return fnv1a((const unsigned char *)HS_SONAME, strlen(HS_SONAME)); }
static void header_write(unsigned char *out, int mode, const unsigned char *payload, size_t n) {
    put64(out, STATE_MAGIC);
    out[4] = (unsigned char)mode;
    put64(out + 8, build_id());
    put64(out + 16, (uint64_t)n);
    put64(out + 24, fnv1a(payload, n));
}
/* the payload of a serialised state, or NULL if the bytes are not one (``mode``: its guard state) */
static const unsigned char *header_read(const unsigned char *in, size_t size, int *mode, size_t *n) {
    if (in == NULL || size < STATE_HEADER) return NULL;
    if ((get64(in) & 0xffffffffu) != STATE_MAGIC || get64(in + 8) != build_id()) return NULL;
    *mode = in[4];
    *n = (size_t)get64(in + 16);
    if (*n != size - STATE_HEADER || fnv1a(in + STATE_HEADER, *n) != get64(in + 24)) return NULL;
    if (!(*mode & ST_ALIVE) || (*mode & (*mode - 1))) return NULL;   /* one state bit, not broken */
    return in + STATE_HEADER;
}

/* ---- one core per guard build in a process ----------------------------------------------------------- */
/* 1 if this copy of the guard serves the calls itself, 0 if an earlier copy of the same build does: then
   ``forward`` (the caller's table of the core's functions) is filled by ``resolve``.  The core pins itself
   (its pool and pythonfmu's instances outlive a host that unloads it); other copies do not, and unmap when
   the host unloads them. */
static const char hs_local_anchor = 0;   /* static: never interposed, even when a host loads with RTLD_GLOBAL */
static int core_route(void (*resolve)(void *core_handle)) {
    void *anchor = (void *)&hs_local_anchor;
    void *h = dlopen(HS_SONAME, RTLD_NOW | RTLD_NOLOAD);
    Dl_info mine, first;
    int self = 1;
    if (h) {
        void *sym = dlsym(h, "hydroservo_guard_anchor");
        if (sym && dladdr(anchor, &mine) && dladdr(sym, &first) && mine.dli_fbase != first.dli_fbase) {
            resolve(h);   /* keeps the reference dlopen took: the core is pinned anyway */
            self = 0;
        } else {
            dlclose(h);
        }
    }
    if (self && dladdr(anchor, &mine) && mine.dli_fname) dlopen(mine.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    return self;
}

/* ---- the instance pool --------------------------------------------------------------------------------- */
/* at most this many freed instances are kept; HYDROSERVO_INSTANCE_POOL=N sets another limit, 0 none */
#define POOL_MAX 64
static int pool_limit(void) {
    const char *env = getenv("HYDROSERVO_INSTANCE_POOL");
    return env && *env ? atoi(env) : POOL_MAX;
}

/* Keep guard record ``g`` (a struct with ``char name[]`` and ``next``) in the pool ``pool`` of ``size``
   entries under ``lock``, newest first: ``pooled`` says whether it was kept (not when the pool is off or the
   name did not fit), ``evicted`` is the oldest entry taken out because the pool was full (kept ones of a
   deleted extraction folder would never match again), or NULL.  The caller frees what was not kept. */
#define POOL_KEEP(T, g, pool, size, lock, pooled, evicted)                                     \
    do {                                                                                       \
        pthread_mutex_lock(&(lock));                                                           \
        int limit_ = pool_limit();                                                             \
        (pooled) = limit_ > 0 && strlen((g)->name) < sizeof((g)->name) - 1;                    \
        if (pooled) {                                                                          \
            if ((size) >= limit_) {                                                            \
                T **link_ = &(pool);                                                           \
                while ((*link_)->next) link_ = &(*link_)->next;                                \
                (evicted) = *link_;                                                            \
                *link_ = NULL;                                                                 \
                (size)--;                                                                      \
            }                                                                                  \
            (g)->next = (pool);                                                                \
            (pool) = (g);                                                                      \
            (size)++;                                                                          \
        }                                                                                      \
        pthread_mutex_unlock(&(lock));                                                         \
    } while (0)

/* ---- libpython for hosts that are not Python ------------------------------------------------------------ */
#ifndef HS_BUILD_LIBPYTHON
#define HS_BUILD_LIBPYTHON ""
#endif
/* HYDROSERVO_LIBPYTHON, if set, is the only libpython tried (an override that cannot be loaded is an error,
   not a silent fallback); else the libpython the FMU was built with (a C host on the build machine then
   needs nothing), then the usual names.  0 if no libpython could be loaded (``tried`` says what was tried). */
static int ensure_python(char *tried, size_t n) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) return 1;   /* host is Python or preloaded it */
    const char *env = getenv("HYDROSERVO_LIBPYTHON");
    const char *names[] = {HS_BUILD_LIBPYTHON, "libpython3.13.so.1.0", "libpython3.12.so.1.0",
                           "libpython3.11.so.1.0", "libpython3.10.so.1.0", "libpython3.so"};
    tried[0] = '\0';
    if (env && *env) {
        if (dlopen(env, RTLD_NOW | RTLD_GLOBAL)) return 1;
        snprintf(tried, n, "HYDROSERVO_LIBPYTHON=%s: %s", env, dlerror());
        return 0;
    }
    for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++) {
        if (!*names[i]) continue;
        if (dlopen(names[i], RTLD_NOW | RTLD_GLOBAL)) return 1;
        size_t used = strlen(tried);
        snprintf(tried + used, n - used, "%s%s", used ? ", " : "", names[i]);
    }
    return 0;
}

/* the path of ``loc``: a file: URI (FMI 2.0's resource location; percent-escapes decoded) or a path as it is */
static void uri_to_path(const char *loc, char *path, size_t n) {
    const char *p = loc;
    int uri = strncmp(p, "file:", 5) == 0;
    if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (uri) p += 5;
    if (uri && strncmp(p, "localhost/", 10) == 0) p += 9;
    size_t j = 0;
    for (size_t i = 0; p[i] && j + 1 < n; i++) {
        unsigned int hex;
        if (uri && p[i] == '%' && p[i + 1] && p[i + 2] && sscanf(p + i + 1, "%2x", &hex) == 1) { path[j++] = (char)hex; i += 2; }
        else path[j++] = p[i];
    }
    path[j] = '\0';
}

/* dlopen ``name`` from the folder of this guard, or, if that folder is gone (the core's extraction folder
   was deleted before it ever loaded pythonfmu), from ``platform`` beside the resources folder ``resources``
   of the instantiation at hand; NULL if both fail */
static void *open_beside_guard(const char *name, const char *resources, const char *platform) {
    Dl_info info;
    if (resources && *resources) {
        char path[4096], alt[4200];
        snprintf(path, sizeof(path), "%s", "");
        if (dladdr((void *)&hs_local_anchor, &info) && info.dli_fname) {
            snprintf(path, sizeof(path), "%s", info.dli_fname);
            char *slash = strrchr(path, '/');
            if (slash) slash[1] = '\0';
            size_t used = strlen(path);
            snprintf(path + used, sizeof(path) - used, "%s", name);
            void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (lib) return lib;
        }
        uri_to_path(resources, path, sizeof(path));
        size_t len = strlen(path);
        while (len > 0 && path[len - 1] == '/') path[--len] = '\0';
        char *slash = strrchr(path, '/');
        if (slash) *slash = '\0';
        snprintf(alt, sizeof(alt), "%s/binaries/%s/%s", path, platform, name);
        return dlopen(alt, RTLD_NOW | RTLD_LOCAL);
    }
    if (!dladdr((void *)&hs_local_anchor, &info) || !info.dli_fname) return NULL;
    char path[4096];
    snprintf(path, sizeof(path), "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    size_t used = strlen(path);
    snprintf(path + used, sizeof(path) - used, "%s", name);
    return dlopen(path, RTLD_NOW | RTLD_LOCAL);
}

/* the resource folder ``loc`` (a file:// URI in FMI 2.0, a path in FMI 3.0) no longer exists: a pooled
   instance of it can never be handed out again (FMPy deletes its extraction folder after each call) */
static int folder_gone(const char *loc) {
    if (!loc || !*loc) return 0;
    char path[4096];
    uri_to_path(loc, path, sizeof(path));
    struct stat st;
    return stat(path, &st) != 0;
}

/* ---- one load of libpython and pythonfmu(3)'s library per process and build -------------------------- */
static void *g_lib = NULL;
static void (*p_finalize)(void) = NULL;
static char g_load_error[1024] = "";
static pthread_mutex_t g_load_lock = PTHREAD_MUTEX_INITIALIZER;

/* pythonfmu(3) releases its static Python state twice at process exit (its C++ static destructor, then its
   library destructor calling finalizePythonInterpreter on the destroyed object), which corrupts the heap of
   the host now and then.  Releasing it first, from an atexit handler registered after that library was
   loaded (so it runs before its static destructors), leaves both later releases with nothing to do. */
static void release_pythonfmu_state(void) {
    g_finalized = 1;   /* calls after this (a host's own exit-time clean-up) are refused: Python is gone */
    if (p_finalize) p_finalize();
}

/* libpython, then ``name`` beside the guard (or in ``platform`` beside the instantiation's ``resources``);
   ``bind`` takes its functions.  Once per process when it succeeds; a failed load is tried again at the next
   instantiation.  0 with ``g_load_error`` saying why. */
static int load_library(const char *name, const char *platform, const char *resources, void (*bind)(void *lib)) {
    pthread_mutex_lock(&g_load_lock);
    if (g_lib == NULL) {
        char tried[768];
        void *lib = NULL;
        if (!ensure_python(tried, sizeof(tried)))
            snprintf(g_load_error, sizeof(g_load_error), "cannot load libpython (tried %s); set HYDROSERVO_LIBPYTHON "
                     "to the libpython of a Python that has numpy and scipy, or preload it", tried);
        else if ((lib = open_beside_guard(name, resources, platform)) == NULL)
            snprintf(g_load_error, sizeof(g_load_error), "cannot load %s beside the guard: %s", name, dlerror());
        else {
            bind(lib);
            p_finalize = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
            atexit(release_pythonfmu_state);
            g_lib = lib;
        }
    }
    int ok = g_lib != NULL;
    pthread_mutex_unlock(&g_load_lock);
    return ok;
}

/* the guard's table of the core's exports, filled in a copy that forwards (each guard defines it) */
static void resolve_core(void *core_handle);
static pthread_once_t g_route_once = PTHREAD_ONCE_INIT;
static int g_self = 1;
static void decide_route(void) { g_self = core_route(resolve_core); }
/* 1 if this copy serves the calls itself (see core_route) */
static int route_self(void) {
    pthread_once(&g_route_once, decide_route);
    return g_self;
}
#define ROUTE(name, args) do { if (!route_self()) return q_##name args; } while (0)

/* Take out of ``pool`` (``size`` entries, under ``lock``) the records of type ``T`` whose extraction folder
   ``resources`` is gone (they could never be matched again) and release each with ``release(record)``. */
#define POOL_SWEEP(T, pool, size, lock, release)                                                \
    do {                                                                                       \
        T *gone_ = NULL;                                                                       \
        pthread_mutex_lock(&(lock));                                                           \
        for (T **link_ = &(pool); *link_;) {                                                   \
            T *c_ = *link_;                                                                    \
            if (folder_gone(c_->resources)) { *link_ = c_->next; (size)--; c_->next = gone_; gone_ = c_; } \
            else link_ = &c_->next;                                                            \
        }                                                                                      \
        pthread_mutex_unlock(&(lock));                                                         \
        while (gone_) { T *next_ = gone_->next; release(gone_); gone_ = next_; }               \
    } while (0)

/* a (new or pooled) record starts as a fresh instance for its host */
static void base_attach(GuardBase *b, int loggingOn, void (*say)(GuardBase *, int, const char *)) {
    b->host_logging = loggingOn;
    b->state = ST_INSTANTIATED;
    b->error_logged = 0;
    b->busy = 0;
    b->say = say;
    b->inputs_known = 0;
    b->linked = 0;
    b->direct_fn = b->direct_self = NULL;
    b->direct_used = 0;
    b->last_time = 0.0;
    native_forget(b);
}

/* ---- the inputs: finite-value check at each step, no Python work for a value that did not change ----- */
static unsigned int g_input_vrs[N_VARS];
static size_t g_n_inputs = 0;
static pthread_once_t g_inputs_once = PTHREAD_ONCE_INIT;
static void find_inputs(void) {
    for (size_t r = 0; r < N_VARS; r++)
        if (VAR_KINDS[r] == VK_INPUT) g_input_vrs[g_n_inputs++] = (unsigned int)r;
}
/* the value references of the FMU's inputs (``*n`` of them) */
static const unsigned int *input_vrs(size_t *n) {
    pthread_once(&g_inputs_once, find_inputs);
    *n = g_n_inputs;
    return g_input_vrs;
}

/* after a set that the FMU took: the values it now holds */
static void inputs_took(GuardBase *b, const unsigned int vr[], size_t nvr, const double value[]) {
    if (!b->inputs_known) return;
    for (size_t i = 0; i < nvr; i++)
        if (VAR_KINDS[vr[i]] == VK_INPUT) b->value[vr[i]] = value[i];
}

/* the values of a set in step mode that differ (bit for bit) from what the FMU holds, into ``cvr``/``cval``
   (room for N_VARS); their number, or -1 if they cannot be told (inputs not known, too many references) */
static long inputs_changed(GuardBase *b, const unsigned int vr[], size_t nvr, const double value[],
                           unsigned int cvr[], double cval[]) {
    if (!b->inputs_known || b->state != ST_STEP || nvr > N_VARS) return -1;
    long m = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (memcmp(&b->value[vr[i]], &value[i], sizeof(double)) == 0) continue;
        cvr[m] = vr[i];
        cval[m++] = value[i];
    }
    return m;
}

/* ---- the exchange block: inputs and outputs in step mode without a call into Python ----------------- */
/* In step mode a host's set of inputs is written into the block and not forwarded: the adapter takes the
   inputs from the block at the start of its step when XW_PENDING is set; at the end of a step it writes its
   outputs there and sets XW_FRESH, and a host's get of inputs and outputs is answered from the block.  Every
   other call into Python is preceded by a forwarded set of the pending inputs (``sync``): whatever reads the
   inputs there (a state, a get of a parameter) sees what the host set.  One call into Python per step and
   FMU instead of three (measured in docs/performance.md).  The adapter side: components/adapters/base.py
   (``_link``).  HYDROSERVO_EXCHANGE=0 turns it off (every call forwarded, as before). */
/* the value reference of the link call: a set of (block address, N_VARS) the guard makes itself after each
   instantiation and reset; never a variable (check_real_vrs refuses it from a host) */
#define HS_LINK_VR 2147480000u

static int exchange_enabled(void) {
    const char *env = getenv("HYDROSERVO_EXCHANGE");
    return !(env && env[0] == '0');
}

/* the link call's values: the block's address (exact in a double below 2^53) and its length; 0 if the
   address is not exact in a double or the exchange is off */
static int link_values(GuardBase *b, double v[2]) {
    uintptr_t a = (uintptr_t)b->value;
    b->linked = 0;
    b->direct_fn = b->direct_self = NULL;
    native_forget(b);
    for (int w = 0; w < XW_WORDS; w++) b->value[N_VARS + w] = 0.0;
    if (!exchange_enabled() || (uint64_t)a >= ((uint64_t)1 << 53)) return 0;
    v[0] = (double)a;
    v[1] = (double)N_VARS;
    return 1;
}
/* ---- the direct step: a step called in Python without pythonfmu(3)'s doStep ------------------------- */
/* pythonfmu(3)'s doStep looks the method up by name, builds its arguments from a format, checks the result's
   attributes and scans the log queue, 0.3-0.8 us of a step (docs/performance.md).  When the adapter handed
   over its step function and instance with the link (XW_STEP_FN, XW_SELF), a step in step mode calls
   ``_direct_step(instance, t, h)`` (components/adapters/base.py) through the Python C API, resolved at run
   time from the libpython already loaded; it returns the step's status, plus HS_DIRECT_FLUSH when the step
   left log messages, which a zero-length get through pythonfmu(3) then delivers (pythonfmu delivers its log
   queue after every call).  The guard answers fmi2LastSuccessfulTime / fmi3DoStep's lastSuccessfulTime for
   such steps itself.  HYDROSERVO_DIRECT_STEP=0 turns it off (every step through pythonfmu(3)); so does the
   exchange block's switch. */
#define HS_DIRECT_FLUSH 8
typedef void *HsPy;
static int (*hs_gil_ensure)(void) = NULL;            /* PyGILState_Ensure; PyGILState_STATE is an enum */
static void (*hs_gil_release)(int) = NULL;
static HsPy (*hs_float)(double) = NULL;               /* PyFloat_FromDouble */
static HsPy (*hs_call)(HsPy, ...) = NULL;             /* PyObject_CallFunctionObjArgs */
static long (*hs_as_long)(HsPy) = NULL;               /* PyLong_AsLong */
static void (*hs_decref)(HsPy) = NULL;                /* Py_DecRef */
static void (*hs_err_clear)(void) = NULL;             /* PyErr_Clear */
static int g_py_api = 0;
static pthread_once_t g_py_api_once = PTHREAD_ONCE_INIT;
static void resolve_py_api(void) {
    hs_gil_ensure = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    hs_gil_release = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    hs_float = (HsPy(*)(double))dlsym(RTLD_DEFAULT, "PyFloat_FromDouble");
    hs_call = (HsPy(*)(HsPy, ...))dlsym(RTLD_DEFAULT, "PyObject_CallFunctionObjArgs");
    hs_as_long = (long (*)(HsPy))dlsym(RTLD_DEFAULT, "PyLong_AsLong");
    hs_decref = (void (*)(HsPy))dlsym(RTLD_DEFAULT, "Py_DecRef");
    hs_err_clear = (void (*)(void))dlsym(RTLD_DEFAULT, "PyErr_Clear");
    g_py_api = hs_gil_ensure && hs_gil_release && hs_float && hs_call && hs_as_long && hs_decref && hs_err_clear;
}
static int direct_enabled(void) {
    const char *env = getenv("HYDROSERVO_DIRECT_STEP");
    if (env && env[0] == '0') return 0;
    pthread_once(&g_py_api_once, resolve_py_api);
    return g_py_api;
}

/* the adapter's step called directly: its code (status, plus HS_DIRECT_FLUSH), or -1 if the call into Python
   itself failed (no result: the step counts as failed) */
static int direct_step(GuardBase *b, double t, double h) {
    int gil = hs_gil_ensure();
    HsPy ft = hs_float(t), fh = hs_float(h);
    int code = -1;
    if (ft && fh) {
        HsPy r = hs_call((HsPy)b->direct_fn, (HsPy)b->direct_self, ft, fh, (HsPy)NULL);
        if (r) {
            long v = hs_as_long(r);
            hs_decref(r);
            if (v >= 0 && v < 16) code = (int)v;
        }
    }
    if (ft) hs_decref(ft);
    if (fh) hs_decref(fh);
    if (code < 0) hs_err_clear();
    hs_gil_release(gil);
    return code;
}

/* ---- the native step: a step that never enters Python ---------------------------------------------- */
/* An adapter whose step has a compiled form (components/native/kernels.c, "the native steps": every FMU's,
   a sampled controller's between its samples) hands over with the link its address
   and memory (XW_NATIVE_FN, XW_NATIVE_MEM), plus the Python function that brings the adapter up to date
   (XW_PULL_FN, components/adapters/base.py: ``_native_pull``).  A step in step mode then calls the native
   step on the exchange block, without the GIL and without Python, when the adapter's last own step left the
   memory current (its NM_READY word); if it declines the step (see kernels.c), the adapter is brought up to
   date and takes the step in Python.  The adapter's Python attributes (its outputs, its state, its clock) lag
   behind the native steps (``py_stale``) until the next call into Python: every such call is preceded by
   ``native_pull`` (the guards' ``sync``, and the direct step; a state restore, which replaces all of it, goes
   on when that fails).  HYDROSERVO_NATIVE_STEP=0 turns it off. */
enum { NM_READY = 0 };   /* kernels.c: the memory's first word */
static int native_enabled(void) {
    const char *env = getenv("HYDROSERVO_NATIVE_STEP");
    return !(env && env[0] == '0');
}

/* the adapter brought up to date after native steps (none: nothing to do); 0 if that failed: said at
   ``level`` here, the native step then off for this instance, and the adapter's own message (the exception's
   traceback, ``_native_pull``) left in pythonfmu(3)'s log queue for the caller to deliver (a flush) */
static int native_pull_at(GuardBase *b, const char *fn, int level) {
    if (!b->py_stale) return 1;
    b->py_stale = 0;
    int was = b->busy;
    b->busy = 1;
    int gil = hs_gil_ensure();
    long v = -1;
    HsPy r = hs_call((HsPy)b->pull_fn, (HsPy)b->direct_self, (HsPy)NULL);
    if (r) {
        v = hs_as_long(r);
        hs_decref(r);
    }
    if (v != 0) hs_err_clear();
    hs_gil_release(gil);
    b->busy = was;
    if (v == 0) return 1;
    native_forget(b);
    sayf(b, level, "%s: the FMU's Python state could not be brought up to date after its compiled steps", fn, NULL);
    return 0;
}
static int native_pull(GuardBase *b, const char *fn) { return native_pull_at(b, fn, HS_ERROR); }

/* a direct step of a linked instance (``b->direct_fn`` set, the caller's checks done): the step's status for
   ``finish`` (``fn`` names the call).  ``flush`` has pythonfmu(3) deliver the log messages the step left (a
   zero-length get) and returns its status: a Fatal there means pythonfmu(3) released the instance. */
static int direct_run(GuardBase *b, double t, double h, int (*flush)(GuardBase *), const char *fn) {
    b->busy = 1;
    if (b->native_fn && b->native_mem[NM_READY] == 1.0 && b->native_fn(b->native_mem, b->value, t, h) == 0) {
        b->value[N_VARS + XW_FRESH] = 1.0;  /* the native step wrote the outputs into the block */
        b->py_stale = 1;
        b->last_time = t + h;
        b->direct_used = 1;
        return HS_OK;
    }
    if (!native_pull(b, fn)) {               /* declined: Python takes the step, once it is up to date */
        b->direct_used = 1;
        return flush(b) == HS_FATAL ? HS_FATAL : HS_ERROR;   /* the adapter's message to the host */
    }
    int code = direct_step(b, t, h);
    int flushed = HS_OK;
    if (code < 0) sayf(b, HS_ERROR, "%s: the call of the step into Python failed", fn, NULL);
    else if (code & HS_DIRECT_FLUSH) flushed = flush(b);
    int s = code < 0 ? HS_ERROR : (code & 7);
    if (flushed == HS_FATAL) s = HS_FATAL;
    else if (flushed > HS_WARNING && s < HS_ERROR) s = HS_ERROR;
    if (s == HS_OK) b->last_time = t + h;
    else if (s == HS_DISCARD) b->last_time = t;
    b->direct_used = 1;
    return s;
}

/* after the link call: the adapter wrote the block's length into XW_ACK, and the direct step's objects */
static void link_took(GuardBase *b) {
    b->linked = b->value[N_VARS + XW_ACK] == (double)N_VARS;
    double fn = b->value[N_VARS + XW_STEP_FN], self = b->value[N_VARS + XW_SELF];
    if (b->linked && fn > 0.0 && self > 0.0 && direct_enabled()) {
        b->direct_fn = (void *)(uintptr_t)fn;
        b->direct_self = (void *)(uintptr_t)self;
        double nfn = b->value[N_VARS + XW_NATIVE_FN], mem = b->value[N_VARS + XW_NATIVE_MEM];
        double pull = b->value[N_VARS + XW_PULL_FN];
        if (nfn > 0.0 && mem > 0.0 && pull > 0.0 && native_enabled()) {
            b->native_fn = (int (*)(double *, double *, double, double))(uintptr_t)nfn;
            b->native_mem = (double *)(uintptr_t)mem;
            b->pull_fn = (void *)(uintptr_t)pull;
        }
    }
}

/* the link call (after each instantiation and reset: pythonfmu(3)'s reset makes a new Python object): the
   block's address and length set into the adapter at HS_LINK_VR by ``set`` (the edition's set of floats,
   its status), then its acknowledgement read */
static void link_with(GuardBase *b, int (*set)(GuardBase *, const unsigned int vr[2], const double v[2])) {
    double v[2];
    if (!link_values(b, v)) return;
    const unsigned int vr[2] = {HS_LINK_VR, HS_LINK_VR + 1};
    int was = b->busy;
    b->busy = 1;
    int s = set(b, vr, v);
    b->busy = was;
    if (s <= HS_WARNING && !b->error_logged) link_took(b);
}

/* a get answered from the block: step mode, linked, only inputs (known) and outputs (written by the last
   step), checked references; 1 if answered */
static int fast_get(GuardBase *b, const unsigned int vr[], size_t nvr, double out[]) {
    if (!b->linked || b->state != ST_STEP || b->value[N_VARS + XW_FRESH] != 1.0) return 0;
    for (size_t i = 0; i < nvr; i++) {
        int k = VAR_KINDS[vr[i]];
        if (k != VK_OUTPUT && !(k == VK_INPUT && b->inputs_known)) return 0;
    }
    for (size_t i = 0; i < nvr; i++) out[i] = b->value[vr[i]];
    return 1;
}

/* a set of inputs (checked references) kept in the block for the next step: step mode, linked, inputs
   known; 1 if kept */
static int fast_set(GuardBase *b, const unsigned int vr[], size_t nvr, const double value[]) {
    if (!b->linked || b->state != ST_STEP || !b->inputs_known) return 0;
    int changed = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (memcmp(&b->value[vr[i]], &value[i], sizeof(double)) == 0) continue;
        b->value[vr[i]] = value[i];
        changed = 1;
    }
    if (changed) b->value[N_VARS + XW_PENDING] = 1.0;
    return 1;
}

/* before a forwarded call: the inputs the adapter has not taken yet (into ``v``, their references are
   input_vrs), their number or 0; the outputs in the block count as stale unless ``keep_fresh`` (a get) */
static size_t pending_inputs(GuardBase *b, double v[], int keep_fresh) {
    if (!keep_fresh) b->value[N_VARS + XW_FRESH] = 0.0;
    if (!b->linked || b->value[N_VARS + XW_PENDING] == 0.0 || b->state == ST_BROKEN) return 0;
    size_t n;
    const unsigned int *vrs = input_vrs(&n);
    for (size_t i = 0; i < n; i++) v[i] = b->value[vrs[i]];
    b->value[N_VARS + XW_PENDING] = 0.0;
    return n;
}

/* 1 if every input is finite; else log "<instance>: input <name> = <value> <unit> at t = <t> s is not finite"
   (the adapters' own words, base.py) for the first that is not, and 0 */
static int inputs_finite(GuardBase *b, const char *instance, double t) {
    size_t n;
    const unsigned int *vrs = input_vrs(&n);
    for (size_t i = 0; i < n; i++) {
        double v = b->value[vrs[i]];
        if (isfinite(v)) continue;
        const char *name = VAR_NAMES[vrs[i]], *unit = VAR_UNITS[vrs[i]];
        size_t size = strlen(instance ? instance : "") + strlen(name) + strlen(unit) + 96;
        char *msg = (char *)malloc(size);
        if (!msg) return 0;
        snprintf(msg, size, "%s: input %s = %s %s at t = %.9g s is not finite", instance ? instance : "", name,
                 isnan(v) ? "nan" : v > 0 ? "inf" : "-inf", unit, t);
        b->say(b, HS_ERROR, msg);
        free(msg);
        return 0;
    }
    return 1;
}

static int same(const char *a, const char *b) { return strcmp(a ? a : "", b ? b : "") == 0; }

static char *copy(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s ? s : "", n);
    return d;
}

/* a non-empty instance name (FMI 2.0 and 3.0 both require one) */
static int name_ok(const char *s) { return s != NULL && *s != '\0'; }

#endif
