#include "apps/valve/preview.h"
#include "apps/valve/dataset.h"
#include "mesh/render.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const unsigned char colours[VALVE_N_COMP][3] = {{255, 220, 0}, {230, 40, 40}, {40, 200, 60}, {60, 110, 255}};

int valve_write_png(const char *path, const unsigned char *rgb, int w, int h) {
    hg_afile out;
    if (!hg_afile_open(&out, path, "wb")) return -1;
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!png || !info || setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        hg_afile_abort(&out);
        return hg_fail("%s: libpng failed", path);
    }
    png_init_io(png, out.f);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (int y = 0; y < h; y++) png_write_row(png, (png_const_bytep)(rgb + (size_t)3 * w * y));
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    return hg_afile_commit(&out);
}

int valve_write_preview(const char *path, const volume *v, const mesh *m, int scale) {
    if (scale < 1 || scale > 16) return hg_fail("preview: scale %d (1 to 16)", scale);
    int64_t dims[3] = {v->nx, v->ny, v->nz};
    /* panel p fixes axis `fixed[p]` at the middle; columns run along u[p], rows along w[p] */
    const int fixed[3] = {2, 1, 0}, u_ax[3] = {0, 0, 1}, w_ax[3] = {1, 2, 2};
    int pw[3], ph[3], W = 0, H = 0;
    for (int p = 0; p < 3; p++) {
        pw[p] = (int)dims[u_ax[p]] * scale;
        ph[p] = (int)dims[w_ax[p]] * scale;
        W += pw[p];
        if (ph[p] > H) H = ph[p];
    }
    if ((int64_t)W * H > 64 << 20) return hg_fail("preview: %dx%d pixels is too large", W, H);
    unsigned char *rgb = calloc((size_t)3 * W * H, 1);
    hex_locator *loc[VALVE_N_COMP] = {0};
    int rc = -1;
    if (!rgb) { hg_fail("preview: out of memory"); goto done; }
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const mesh_set *s = mesh_find_elset(m, valve_components[k]);
        if (s && !(loc[k] = hex_locator_new(m, s))) goto done;
    }
    int x0 = 0;
    for (int p = 0; p < 3; p++) {
        #pragma omp parallel for schedule(dynamic, 4)
        for (int y = 0; y < ph[p]; y++)
            for (int x = 0; x < pw[p]; x++) {
                double ijk[3], xyz[3];
                ijk[fixed[p]] = (double)(dims[fixed[p]] - 1) / 2.0;
                ijk[u_ax[p]] = (x + 0.5) / scale - 0.5;
                ijk[w_ax[p]] = (double)dims[w_ax[p]] - 1 - ((y + 0.5) / scale - 0.5); /* up is +axis */
                double g = volume_sample_voxel(v, ijk, 0.0);
                double c[3] = {g, g, g};
                volume_voxel_to_world(v, ijk, xyz);
                for (int k = 0; k < VALVE_N_COMP; k++)
                    if (loc[k] && hex_locator_find(loc[k], xyz, NULL) >= 0) {
                        for (int q = 0; q < 3; q++) c[q] = 0.35 * g + 0.65 * colours[k][q] / 255.0;
                        break;
                    }
                unsigned char *px = rgb + 3 * ((size_t)y * W + x0 + x);
                for (int q = 0; q < 3; q++) px[q] = (unsigned char)(255.0 * (c[q] < 0 ? 0 : c[q] > 1 ? 1 : c[q]) + 0.5);
            }
        x0 += pw[p];
    }
    rc = valve_write_png(path, rgb, W, H);
done:
    for (int k = 0; k < VALVE_N_COMP; k++) hex_locator_free(loc[k]);
    free(rgb);
    return rc;
}
