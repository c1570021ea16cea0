/* Part of libhexgrad.so only: once libgomp has read its settings (its constructor runs before
 * this one, libgomp being a dependency), take back the OMP_WAIT_POLICY that libhexgrad_omp.so
 * set for it (omp_passive.c), so that the program's child processes inherit its original
 * environment. */
#include <stdlib.h>

extern int hg_omp_passive_set;

__attribute__((constructor)) static void hg_omp_restore_env(void) {
    if (hg_omp_passive_set) unsetenv("OMP_WAIT_POLICY");
    hg_omp_passive_set = 0;
}
