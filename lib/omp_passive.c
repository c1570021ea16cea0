/* libhexgrad_omp.so: idle OpenMP threads sleep in every program linking libhexgrad.so.
 *
 * Threads that spin between parallel regions (libgomp's default: about 300000 spins, a few ms,
 * after each region) take the cores from the work that runs on one thread; on a loaded or SMT
 * machine a program ran ~10x slower (issue 18). libgomp reads OMP_WAIT_POLICY once, in its own
 * ELF constructor, so setting it from libhexgrad.so is too late: libhexgrad.so needs libgomp,
 * and the dynamic loader initialises a library's dependencies first. This object is a
 * separate library that needs nothing but libc and is libhexgrad.so's last DT_NEEDED, after
 * libgomp: the loader (glibc >= 2.35, dependency sort by depth-first search) initialises
 * objects without a dependency between them in the reverse of their load order, so this one
 * runs right after libc and before libgomp. A program linking libhexgrad.a gets the same
 * through hexgrad.pc's Libs.private (pkg-config --static): -lgomp, then this library, so that
 * the executable's DT_NEEDED name libgomp first (a constructor in the executable itself would
 * run after libgomp's, and a .preinit_array entry runs before libc's own initialisation,
 * which resets the environment). Checked by tests/install_check.sh (GOMP_SPINCOUNT as libgomp
 * reports it with OMP_DISPLAY_ENV=verbose), for both links.
 *
 * A wait policy or spin count the user chose is left alone. libhexgrad.so's own constructor
 * (omp_restore.c), which runs after libgomp's, removes the variable again, so that child
 * processes see the environment the program was started with (a static link keeps it set:
 * its children sleep when idle too). */
#include <stdlib.h>

int hg_omp_passive_set; /* 1: this library set OMP_WAIT_POLICY (omp_restore.c unsets it) */

__attribute__((constructor)) static void hg_omp_prefer_passive(void) {
    if (getenv("OMP_WAIT_POLICY") || getenv("GOMP_SPINCOUNT")) return;
    hg_omp_passive_set = setenv("OMP_WAIT_POLICY", "passive", 0) == 0;
}
