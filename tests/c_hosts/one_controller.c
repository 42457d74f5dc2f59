/* A minimal FMI 2.0 co-simulation host in C (no Python linked in): loads one controller FMU's linux64
 * shared object with dlopen, instantiates it with its resources/ URI, steps it STEPS times by STEP s
 * and prints its status and ref_theta. Built by tests/test_python_controller.py to check what a C host
 * needs to run an exported (pythonfmu) controller: without libpython in the process dlopen fails
 * (undefined symbol _Py_NoneStruct); with LD_PRELOAD of a CPython 3 shared library it runs.
 *
 * usage: one_controller SHARED_OBJECT GUID RESOURCE_URI VR_REF_THETA VR_STATUS STEPS STEP */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list ap;
    (void)env; (void)category;
    va_start(ap, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#define GET(var, type, name)                                                  \
    type *var = (type *)dlsym(lib, name);                                     \
    if (!var) { fprintf(stderr, "missing %s\n", name); return 3; }

int main(int argc, char **argv) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr_ref, vr_status;
    fmi2Real ref = 0.0;
    fmi2Integer status = 0;
    long k, steps;
    double h;
    void *lib;
    fmi2Component c;
    if (argc != 8) { fprintf(stderr, "usage: %s SO GUID URI VR_REF VR_STATUS STEPS STEP\n", argv[0]); return 2; }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 4; }
    vr_ref = (fmi2ValueReference)atol(argv[4]);
    vr_status = (fmi2ValueReference)atol(argv[5]);
    steps = atol(argv[6]);
    h = atof(argv[7]);
    {
        GET(inst, fmi2InstantiateTYPE, "fmi2Instantiate")
        GET(setup, fmi2SetupExperimentTYPE, "fmi2SetupExperiment")
        GET(enter, fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")
        GET(exit_init, fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")
        GET(do_step, fmi2DoStepTYPE, "fmi2DoStep")
        GET(get_real, fmi2GetRealTYPE, "fmi2GetReal")
        GET(get_int, fmi2GetIntegerTYPE, "fmi2GetInteger")
        GET(terminate, fmi2TerminateTYPE, "fmi2Terminate")
        GET(free_instance, fmi2FreeInstanceTYPE, "fmi2FreeInstance")
        c = inst("c", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 5; }
        if (setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning || enter(c) > fmi2Warning ||
            exit_init(c) > fmi2Warning) { fprintf(stderr, "initialization failed\n"); return 6; }
        for (k = 0; k < steps; k++) {
            if (do_step(c, (double)k * h, h, fmi2True) > fmi2Warning) {
                fprintf(stderr, "fmi2DoStep failed at step %ld\n", k);
                return 7;
            }
        }
        get_real(c, &vr_ref, 1, &ref);
        get_int(c, &vr_status, 1, &status);
        printf("steps=%ld ref_theta=%.17g status=%d\n", steps, ref, (int)status);
        terminate(c);
        free_instance(c);
    }
    return 0;
}
