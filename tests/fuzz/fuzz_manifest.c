/* libFuzzer harness: data set manifest (valve_dataset_load on DIR/manifest.json). The scratch
 * directory holds one small valid case "c0" (a 2^3 image, one-triangle ground truths,
 * landmarks), so that manifests naming it run the whole case loader. */
#include "tests/fuzz/fuzz_common.h"
#include "apps/valve/dataset.h"
#include "mesh/image/volume.h"

static char fuzz_dir[320];

static void put(const char *name, const char *text) {
    char p[512];
    snprintf(p, sizeof p, "%s/%s", fuzz_dir, name);
    if (fuzz_write(p, (const uint8_t *)text, strlen(text))) abort();
}

static void make_case_dir(void) {
    const char *base = fuzz_scratch("");
    snprintf(fuzz_dir, sizeof fuzz_dir, "%s.d", base);
    char p[512];
    mkdir(fuzz_dir, 0700);
    snprintf(p, sizeof p, "%s/c0", fuzz_dir);
    mkdir(p, 0700);
    hg_volume *v = hg_volume_new(2, 2, 2);
    if (!v) abort();
    snprintf(p, sizeof p, "%s/c0/image.nii.gz", fuzz_dir);
    if (hg_volume_write_nifti(v, p)) abort();
    hg_volume_free(v);
    const char *tri = "# vtk DataFile Version 3.0\ntri\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n"
                      "0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n";
    const char *comp[] = {"wall", "leaflet1", "leaflet2", "leaflet3"};
    for (int k = 0; k < 4; k++) {
        char name[64];
        snprintf(name, sizeof name, "c0/gt_%s.vtk", comp[k]);
        put(name, tri);
    }
    put("c0/landmarks.json",
        "{\"landmarks\": {\"commissure1\": [0,0,0], \"commissure2\": [1,0,0], \"commissure3\": [0,1,0],"
        " \"hinge1\": [0,0,1], \"hinge2\": [1,1,0], \"hinge3\": [1,0,1]}}");
}

int fuzz_manifest_input(const uint8_t *data, size_t size) {
    if (!fuzz_dir[0]) make_case_dir();
    char p[512];
    snprintf(p, sizeof p, "%s/manifest.json", fuzz_dir);
    if (fuzz_write(p, data, size)) return 0;
    const char *splits[] = {"train", "all"};
    for (int s = 0; s < 2; s++) {
        valve_dataset d;
        hg_clear_error();
        int rc = valve_dataset_load(&d, fuzz_dir, splits[s], s ? 0 : 2);
        fuzz_check_message(rc != 0);
        if (rc == 0) valve_dataset_free(&d);
    }
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_manifest_input(data, size); }
#endif
