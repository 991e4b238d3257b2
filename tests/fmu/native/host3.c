/* A minimal non-Python FMI 3.0 co-simulation host: loads an FMU's shared library with dlopen,
   instantiates, initialises, sets one input, steps and prints the outputs (the FMI 3.0 twin of host.c).
   Usage: host3 <unzipped FMU dir> <modelIdentifier> <instantiationToken> <input vr> <value> <n steps>
   <step> <output vr>... */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String cat, fmi3String msg) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, cat, msg);
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 9) { fprintf(stderr, "usage\n"); return 2; }
    const char *dir = argv[1], *id = argv[2], *token = argv[3];
    fmi3ValueReference in_vr = (fmi3ValueReference)atoi(argv[4]);
    fmi3Float64 in_val = atof(argv[5]);
    int n = atoi(argv[6]);
    fmi3Float64 h = atof(argv[7]);
    char path[4096], resources[4200];
    snprintf(path, sizeof(path), "%s/binaries/x86_64-linux/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
    LOAD(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
    LOAD(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64TYPE, fmi3SetFloat64)
    LOAD(fmi3GetFloat64TYPE, fmi3GetFloat64)
    LOAD(fmi3DoStepTYPE, fmi3DoStep)
    LOAD(fmi3TerminateTYPE, fmi3Terminate)
    LOAD(fmi3FreeInstanceTYPE, fmi3FreeInstance)
    snprintf(resources, sizeof(resources), "%s/resources/", dir);
    fmi3Instance c = fmi3InstantiateCoSimulation("c_host", token, resources, fmi3False, fmi3False, fmi3False,
                                                 fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
    if (fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning) return 4;
    if (fmi3SetFloat64(c, &in_vr, 1, &in_val, 1) > fmi3Warning) return 4;
    if (fmi3ExitInitializationMode(c) > fmi3Warning) return 4;
    for (int k = 0; k < n; k++) {
        fmi3Boolean event, stop, early;
        fmi3Float64 last;
        if (fmi3SetFloat64(c, &in_vr, 1, &in_val, 1) > fmi3Warning) return 5;
        if (fmi3DoStep(c, k * h, h, fmi3True, &event, &stop, &early, &last) > fmi3Warning) return 5;
    }
    for (int i = 8; i < argc; i++) {
        fmi3ValueReference vr = (fmi3ValueReference)atoi(argv[i]);
        fmi3Float64 v;
        if (fmi3GetFloat64(c, &vr, 1, &v, 1) > fmi3Warning) return 6;
        printf("%.17g\n", v);
    }
    fmi3Terminate(c);
    fmi3FreeInstance(c);
    return 0;
}
