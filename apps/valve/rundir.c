#include "apps/valve/rundir.h"
#include "apps/valve/util.h"
#include "tensor/text.h"
#include "nn/trainer.h"
#include "tensor/error.h"
#include <stdlib.h>
#include <string.h>

int valve_config_diff(const valve_config *a, const valve_config *b, char *key, size_t nk, char *va, char *vb,
                      size_t nv) {
    char *ja = valve_config_to_json(a), *jb = valve_config_to_json(b);
    int rc = ja && jb ? hg_train_config_diff(ja, jb, NULL, key, nk, va, vb, nv) : -1;
    free(ja);
    free(jb);
    return rc;
}

int valve_manifest_hash(const char *dir, char out[32], char legacy[32]) {
    char path[4200];
    snprintf(path, sizeof path, "%s/manifest.json", dir);
    char *txt = valve_read_text(path);
    if (!txt) return -1;
    size_t n = strlen(txt);
    snprintf(out, 32, "fnv1a64:%016llx", (unsigned long long)hg_fnv1a64(txt, n));
    snprintf(legacy, 32, "fnv1a64:%016llx", (unsigned long long)hg_fnv1a64_from(1469598103934665603ull, txt, n));
    free(txt);
    return 0;
}
