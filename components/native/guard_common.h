/*
 * guard_common.h -- what fmi2_guard.c and fmi3_guard.c share: the instance-pool limit, loading libpython
 * for hosts that are not Python, loading pythonfmu's library beside the guard, and two string helpers.
 * Included by both (each is compiled on its own by build_fmus.py).
 */
#ifndef HYDROSERVO_GUARD_COMMON_H
#define HYDROSERVO_GUARD_COMMON_H

#include <dlfcn.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

/* at most this many freed instances are kept; HYDROSERVO_INSTANCE_POOL=N sets another limit, 0 none */
#define POOL_MAX 64
static int pool_limit(void) {
    const char *env = getenv("HYDROSERVO_INSTANCE_POOL");
    return env && *env ? atoi(env) : POOL_MAX;
}

/* a C host (or a tool) has not loaded Python: make libpython's symbols global before pythonfmu needs them */
static void ensure_python(void) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) return;   /* host is Python or preloaded it */
    const char *env = getenv("HYDROSERVO_LIBPYTHON");
    const char *names[] = {env, "libpython3.13.so.1.0", "libpython3.12.so.1.0", "libpython3.11.so.1.0",
                           "libpython3.10.so.1.0", "libpython3.so", NULL};
    for (int i = 0; i < (int)(sizeof(names) / sizeof(names[0])); i++) {
        if (names[i] && dlopen(names[i], RTLD_NOW | RTLD_GLOBAL)) return;
    }
}

/* dlopen ``name`` from the folder of the library that holds ``anchor`` (this guard), after making sure
   libpython is there; the guard then pins itself in memory, so that its pool and pythonfmu's instances
   outlive a host that unloads it.  NULL if either step fails. */
static void *open_beside_guard(void *anchor, const char *name) {
    Dl_info info;
    if (!dladdr(anchor, &info) || !info.dli_fname) return NULL;
    char path[4096];
    strncpy(path, info.dli_fname, sizeof(path) - 64);
    path[sizeof(path) - 64] = '\0';
    char *slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    strncat(path, name, 63);
    ensure_python();
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib) dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    return lib;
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

static int same(const char *a, const char *b) { return strcmp(a ? a : "", b ? b : "") == 0; }

static char *copy(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s ? s : "", n);
    return d;
}

#endif
