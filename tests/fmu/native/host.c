/* A minimal non-Python FMI 2.0 co-simulation host: loads an FMU's shared library with dlopen,
   instantiates, initialises, sets one input, steps and prints the outputs.  Stands for tools such as
   OpenModelica or Simulink.  Usage: host <unzipped FMU dir> <modelIdentifier> <guid> <input vr> <value>
   <n steps> <step> <output vr>... */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat,
                   fmi2String msg, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, cat, msg);
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 9) { fprintf(stderr, "usage\n"); return 2; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    fmi2ValueReference in_vr = (fmi2ValueReference)atoi(argv[4]);
    fmi2Real in_val = atof(argv[5]);
    int n = atoi(argv[6]);
    fmi2Real h = atof(argv[7]);
    char path[4096], uri[4200];
    snprintf(path, sizeof(path), "%s/binaries/linux64/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof(uri), "file://%s/resources", dir);
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) return 4;
    if (fmi2EnterInitializationMode(c) > fmi2Warning) return 4;
    if (fmi2SetReal(c, &in_vr, 1, &in_val) > fmi2Warning) return 4;
    if (fmi2ExitInitializationMode(c) > fmi2Warning) return 4;
    for (int k = 0; k < n; k++) {
        if (fmi2SetReal(c, &in_vr, 1, &in_val) > fmi2Warning) return 5;
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 5;
    }
    for (int i = 8; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real v;
        if (fmi2GetReal(c, &vr, 1, &v) > fmi2Warning) return 6;
        printf("%.17g\n", v);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}
