/* A C host whose own exit-time clean-up (registered before it loaded the FMU) still calls the FMU after the
   guard released Python: the calls must be refused, not crash (tests/guard_test.py).
   usage: exit_host <guard .so> <resource URI> <GUID> */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"
static fmi2Component c; static fmi2FMUstate st = NULL;
static fmi2FreeFMUstateTYPE *FreeS; static fmi2TerminateTYPE *Term; static fmi2FreeInstanceTYPE *FreeI;
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String cat, fmi2String m, ...) { (void)e;(void)n;(void)cat; printf("log %d: %s\n", s, m); }
static void cleanup(void) {
    printf("host cleanup (registered before the FMU was loaded)\n"); fflush(stdout);
    printf("terminate -> %d\n", Term(c)); fflush(stdout);
    printf("free state -> %d\n", FreeS(c, &st)); fflush(stdout);
    FreeI(c); printf("freed instance\n"); fflush(stdout);
}
int main(int argc, char **argv) {
    atexit(cleanup);
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("%s\n", dlerror()); return 1; }
    fmi2InstantiateTYPE *Inst = dlsym(h, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *Setup = dlsym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *Enter = dlsym(h, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *Exit = dlsym(h, "fmi2ExitInitializationMode");
    fmi2GetFMUstateTYPE *GetS = dlsym(h, "fmi2GetFMUstate");
    FreeS = dlsym(h, "fmi2FreeFMUstate"); Term = dlsym(h, "fmi2Terminate"); FreeI = dlsym(h, "fmi2FreeInstance");
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    c = Inst("host", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2False);
    if (!c) { printf("instantiate failed\n"); return 1; }
    Setup(c, 0, 0, 0, 0, 0); Enter(c); Exit(c);
    printf("get state -> %d\n", GetS(c, &st));
    printf("main returns\n"); fflush(stdout);
    return 0;
}
