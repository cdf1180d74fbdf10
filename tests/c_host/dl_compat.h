/*
 * dlopen and dlsym for the test hosts' Windows builds (run under wine): LoadLibraryEx as fmusim
 * loads FMUs (the DLL's folder and the system folders, not PATH) and GetProcAddress. Elsewhere
 * it is <dlfcn.h>.
 */
#ifndef TEST_HOST_DL_COMPAT_H
#define TEST_HOST_DL_COMPAT_H
#ifdef _WIN32
#include <stdio.h>
#include <windows.h>
#define RTLD_NOW 0
#define RTLD_LOCAL 0
static inline void *dlopen(const char *path, int flags) {
    (void)flags;
    return (void *)LoadLibraryExA(path, NULL, LOAD_LIBRARY_SEARCH_DLL_LOAD_DIR |
                                                  LOAD_LIBRARY_SEARCH_DEFAULT_DIRS);
}
static inline void *dlsym(void *lib, const char *name) {
    return (void *)GetProcAddress((HMODULE)lib, name);
}
static inline const char *dlerror(void) {
    static char text[32];
    snprintf(text, sizeof text, "error %lu", (unsigned long)GetLastError());
    return text;
}
#else
#include <dlfcn.h>
#endif
#endif
