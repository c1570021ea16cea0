// DICOM series -> volume through DCMTK (C++, behind the C interface of mesh/image/dicom.h).
// DCMTK parses each file and decodes its pixel data (raw, and with the codecs registered
// below: JPEG baseline/extended/lossless, JPEG-LS, RLE); the geometry, the series checks and
// the ordering are ours.
#include "mesh/image/dicom.h"

#include <dcmtk/config/osconfig.h>
#include <dcmtk/dcmdata/dcrledrg.h>
#include <dcmtk/dcmdata/dctk.h>
#include <dcmtk/dcmjpeg/djdecode.h>
#include <dcmtk/dcmjpls/djdecode.h>
#include <dcmtk/oflog/oflog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

extern "C" {
#include "tensor/error.h"
#include "tensor/geom3.h"
}

namespace {

struct slice {
    std::string path;
    std::string series;
    std::vector<float> values;  // rows x columns, row-major (column index fastest)
    unsigned rows = 0, cols = 0;
    double ipp[3] = {0, 0, 0}, iop[6] = {0, 0, 0, 0, 0, 0};
    double spacing[2] = {1, 1}; // [0] between columns (along r), [1] between rows (along c)
    double pos = 0;             // ipp . n
    std::string tilt;           // GantryDetectorTilt as written ("" if absent)
    double thickness = 0;       // SliceThickness (0 if absent): dz of a one-slice volume
};

// Codecs are registered once per process (DCMTK keeps them in a global list) and
// deregistered at exit (else the list's entries leak); DCMTK's log (warnings on stderr) is
// silenced: our messages say what went wrong, in one line.
void dcmtk_init() {
    static std::once_flag once;
    std::call_once(once, [] {
        OFLog::configure(OFLogger::OFF_LOG_LEVEL);
        DJDecoderRegistration::registerCodecs();
        DJLSDecoderRegistration::registerCodecs();
        DcmRLEDecoderRegistration::registerCodecs();
        std::atexit([] {
            DJDecoderRegistration::cleanup();
            DJLSDecoderRegistration::cleanup();
            DcmRLEDecoderRegistration::cleanup();
        });
    });
}

// n numbers of a multi-valued element (DS); -1 (hg_fail) if absent or not finite.
int get_numbers(DcmDataset *ds, const DcmTagKey &tag, const char *name, int n, double *out, const std::string &path) {
    for (int k = 0; k < n; k++) {
        Float64 v = 0;
        if (ds->findAndGetFloat64(tag, v, (unsigned long)k).bad())
            return hg_fail("%s: no %s (value %d of %d): not a CT slice with its geometry", path.c_str(), name, k + 1, n);
        if (!std::isfinite(v)) return hg_fail("%s: %s is not finite", path.c_str(), name);
        out[k] = v;
    }
    return 0;
}

std::string get_string(DcmDataset *ds, const DcmTagKey &tag) {
    OFString s;
    if (ds->findAndGetOFString(tag, s).bad()) return "";
    return std::string(s.c_str());
}

// One file -> slice; 0 or -1 (hg_fail naming the file).
int read_slice(const std::string &path, slice &s) {
    DcmFileFormat ff;
    OFCondition st = ff.loadFile(path.c_str());
    if (st.bad()) return hg_fail("%s: not a readable DICOM file (%s)", path.c_str(), st.text());
    DcmDataset *ds = ff.getDataset();
    s.path = path;
    Uint16 rows = 0, cols = 0, spp = 1, alloc = 0, stored = 0, pixrep = 0;
    if (ds->findAndGetUint16(DCM_Rows, rows).bad() || ds->findAndGetUint16(DCM_Columns, cols).bad() ||
        !ds->tagExists(DCM_PixelData))
        return hg_fail("%s: not a DICOM image (no Rows, Columns or PixelData)", path.c_str());
    ds->findAndGetUint16(DCM_SamplesPerPixel, spp);
    ds->findAndGetUint16(DCM_BitsAllocated, alloc);
    if (ds->findAndGetUint16(DCM_BitsStored, stored).bad()) stored = alloc;
    ds->findAndGetUint16(DCM_PixelRepresentation, pixrep);
    Sint32 frames = 1;
    ds->findAndGetSint32(DCM_NumberOfFrames, frames);
    if (spp != 1) return hg_fail("%s: %u samples per pixel (colour): a CT slice has one", path.c_str(), spp);
    if (frames > 1)
        return hg_fail("%s: a multi-frame image (%d frames): give a series of single-frame files", path.c_str(), (int)frames);
    if (rows == 0 || cols == 0) return hg_fail("%s: empty image", path.c_str());
    if (!(alloc == 8 || alloc == 16) || stored == 0 || stored > alloc)
        return hg_fail("%s: %u bits allocated, %u stored: CT slices have 8 or 16", path.c_str(), alloc, stored);
    s.rows = rows, s.cols = cols;
    double ps[2];
    if (get_numbers(ds, DCM_ImagePositionPatient, "ImagePositionPatient", 3, s.ipp, path) ||
        get_numbers(ds, DCM_ImageOrientationPatient, "ImageOrientationPatient", 6, s.iop, path) ||
        get_numbers(ds, DCM_PixelSpacing, "PixelSpacing", 2, ps, path))
        return -1;
    s.spacing[0] = ps[1], s.spacing[1] = ps[0];
    const double *r_ = s.iop, *c_ = s.iop + 3;
    double rr = r_[0] * r_[0] + r_[1] * r_[1] + r_[2] * r_[2], cc = c_[0] * c_[0] + c_[1] * c_[1] + c_[2] * c_[2];
    double rc = r_[0] * c_[0] + r_[1] * c_[1] + r_[2] * c_[2];
    if (!(std::fabs(rr - 1) < 1e-3 && std::fabs(cc - 1) < 1e-3 && std::fabs(rc) < 1e-3))
        return hg_fail("%s: ImageOrientationPatient (%g %g %g %g %g %g) is not two orthonormal directions",
                       path.c_str(), r_[0], r_[1], r_[2], c_[0], c_[1], c_[2]);
    if (!(s.spacing[0] > 0 && s.spacing[1] > 0))
        return hg_fail("%s: PixelSpacing %g x %g mm", path.c_str(), ps[0], ps[1]);
    Float64 slope = 1, inter = 0;
    ds->findAndGetFloat64(DCM_RescaleSlope, slope);
    ds->findAndGetFloat64(DCM_RescaleIntercept, inter);
    if (!std::isfinite(slope) || !std::isfinite(inter) || slope == 0)
        return hg_fail("%s: rescale slope %g, intercept %g", path.c_str(), slope, inter);
    // compressed pixel data decoded in place (the registered codecs), then read raw
    DcmXfer xfer(ds->getOriginalXfer());
    if (ds->chooseRepresentation(EXS_LittleEndianExplicit, nullptr).bad() || !ds->canWriteXfer(EXS_LittleEndianExplicit))
        return hg_fail("%s: cannot decode its pixel data (transfer syntax %s)", path.c_str(), xfer.getXferName());
    const size_t n = (size_t)rows * cols;
    s.values.resize(n);
    // stored bits -> integer: mask to BitsStored, sign-extend when PixelRepresentation = 1
    const uint32_t mask = stored >= 32 ? 0xffffffffu : ((1u << stored) - 1);
    auto value = [&](uint32_t raw) {
        raw &= mask;
        double v = (pixrep && (raw >> (stored - 1)) & 1) ? (double)raw - (double)(1ull << stored) : (double)raw;
        return (float)(slope * v + inter);
    };
    unsigned long count = 0;
    if (alloc == 8) {
        const Uint8 *p = nullptr;
        if (ds->findAndGetUint8Array(DCM_PixelData, p, &count).bad() || !p || count < n)
            return hg_fail("%s: pixel data shorter than %u x %u", path.c_str(), rows, cols);
        for (size_t t = 0; t < n; t++) s.values[t] = value(p[t]);
    } else {
        const Uint16 *p = nullptr;
        if (ds->findAndGetUint16Array(DCM_PixelData, p, &count).bad() || !p || count < n)
            return hg_fail("%s: pixel data shorter than %u x %u", path.c_str(), rows, cols);
        for (size_t t = 0; t < n; t++) s.values[t] = value(p[t]);
    }
    s.series = get_string(ds, DCM_SeriesInstanceUID);
    s.tilt = get_string(ds, DCM_GantryDetectorTilt);
    Float64 th = 0;
    if (ds->findAndGetFloat64(DCM_SliceThickness, th).good() && std::isfinite(th)) s.thickness = th;
    return 0;
}

// The files of a series folder, in name order (only for deterministic messages).
int list_folder(const char *dir, std::vector<std::string> &files) {
    std::error_code ec;
    for (const auto &e : std::filesystem::directory_iterator(dir, ec)) {
        std::string base = e.path().filename().string();
        if (base.empty() || base[0] == '.' || base == "DICOMDIR" || e.is_directory(ec)) continue;
        files.push_back(e.path().string());
    }
    if (ec) return hg_fail("%s: cannot list the folder: %s", dir, ec.message().c_str());
    std::sort(files.begin(), files.end());
    if (files.empty()) return hg_fail("%s: no DICOM files in the folder", dir);
    return 0;
}

// The checks of mesh/image/dicom.h, then the volume. slices: read, any order.
hg_volume *assemble(const char *where, std::vector<slice> &sl) {
    const slice &a = sl[0];
    for (const slice &s : sl) {
        if (s.series != a.series)
            return hg_fail("%s: SeriesInstanceUID %s, but %s is %s: a folder must hold one series", s.path.c_str(),
                           s.series.c_str(), a.path.c_str(), a.series.c_str()), nullptr;
        for (int d = 0; d < 6; d++)
            if (std::fabs(s.iop[d] - a.iop[d]) > 1e-4)
                return hg_fail("%s: ImageOrientationPatient differs from %s's: a mixed series", s.path.c_str(),
                               a.path.c_str()), nullptr;
        if (s.rows != a.rows || s.cols != a.cols)
            return hg_fail("%s: %u rows x %u columns, but %s has %u x %u: a mixed series", s.path.c_str(), s.rows, s.cols,
                           a.path.c_str(), a.rows, a.cols), nullptr;
        if (std::fabs(s.spacing[0] - a.spacing[0]) > 1e-4 || std::fabs(s.spacing[1] - a.spacing[1]) > 1e-4)
            return hg_fail("%s: pixel spacing %g x %g mm, but %s has %g x %g: a mixed series", s.path.c_str(),
                           s.spacing[1], s.spacing[0], a.path.c_str(), a.spacing[1], a.spacing[0]), nullptr;
    }
    double n[3];
    hg_cross3(a.iop, a.iop + 3, n);
    for (slice &s : sl) s.pos = s.ipp[0] * n[0] + s.ipp[1] * n[1] + s.ipp[2] * n[2];
    std::stable_sort(sl.begin(), sl.end(), [](const slice &p, const slice &q) { return p.pos < q.pos; });
    double dz = a.thickness > 0 && std::isfinite(a.thickness) ? a.thickness : 1.0;
    if (sl.size() > 1) {
        double dmin = INFINITY;
        for (size_t k = 1; k < sl.size(); k++) {
            double step = sl[k].pos - sl[k - 1].pos;
            if (step < 1e-3)
                return hg_fail("%s: at the same position as %s (%.4g mm along the slice normal)", sl[k].path.c_str(),
                               sl[k - 1].path.c_str(), sl[k].pos), nullptr;
            dmin = std::min(dmin, step);
        }
        for (size_t k = 1; k < sl.size(); k++) {
            double o[3], step = sl[k].pos - sl[k - 1].pos;
            for (int d = 0; d < 3; d++) o[d] = sl[k].ipp[d] - sl[k - 1].ipp[d];
            if (step - dmin > 0.01 * dmin + 0.01)
                return hg_fail("%s: %.4g mm from the previous slice (%s), %.4g mm between others: a gap (missing "
                               "slices) or non-uniform spacing", sl[k].path.c_str(), step, sl[k - 1].path.c_str(),
                               dmin), nullptr;
            double in_plane = 0;
            for (int d = 0; d < 3; d++) in_plane += (o[d] - step * n[d]) * (o[d] - step * n[d]);
            in_plane = std::sqrt(in_plane);
            if (in_plane > 0.01 * step + 0.01)
                return hg_fail("%s: the slices are sheared (%.4g mm along the slice plane per slice%s%s%s): a gantry "
                               "tilt; resample the series onto an orthogonal grid first", sl[k].path.c_str(), in_plane,
                               sl[k].tilt.empty() ? "" : ", GantryDetectorTilt ", sl[k].tilt.c_str(),
                               sl[k].tilt.empty() ? "" : " deg"), nullptr;
        }
        dz = (sl.back().pos - sl[0].pos) / (double)(sl.size() - 1);
    }
    hg_volume *v = hg_volume_new(a.cols, a.rows, (int64_t)sl.size());
    if (!v) return hg_fail("%s: %s", where, hg_error()), nullptr;
    size_t plane = (size_t)a.rows * a.cols;
    for (size_t k = 0; k < sl.size(); k++) std::memcpy(v->data + k * plane, sl[k].values.data(), plane * sizeof(float));
    // LPS voxel -> patient, then x and y negated (RAS)
    const double sign[3] = {-1, -1, 1};
    for (int d = 0; d < 3; d++) {
        v->affine[d][0] = sign[d] * a.iop[d] * a.spacing[0];
        v->affine[d][1] = sign[d] * a.iop[3 + d] * a.spacing[1];
        v->affine[d][2] = sign[d] * n[d] * dz;
        v->affine[d][3] = sign[d] * sl[0].ipp[d];
    }
    return v;
}

}  // namespace

extern "C" int hg_volume_is_dicom(const char *path) {
    if (!path) return 0;
    std::error_code ec;
    if (std::filesystem::is_directory(path, ec)) return 1;
    FILE *f = std::fopen(path, "rb");
    if (!f) return 0;
    char head[132];
    size_t got = std::fread(head, 1, sizeof head, f);
    std::fclose(f);
    return got == sizeof head && !std::memcmp(head + 128, "DICM", 4);
}

extern "C" hg_volume *hg_volume_read_dicom(const char *path) {
    if (!path) return hg_fail("volume_read_dicom: no path"), nullptr;
    try {
        dcmtk_init();
        std::vector<std::string> files;
        std::error_code ec;
        if (std::filesystem::is_directory(path, ec)) {
            if (list_folder(path, files)) return nullptr;
        } else {
            if (!std::filesystem::exists(path, ec)) return hg_fail("%s: no such file or folder", path), nullptr;
            files.push_back(path);
        }
        std::vector<slice> sl(files.size());
        for (size_t t = 0; t < files.size(); t++)
            if (read_slice(files[t], sl[t])) return nullptr;
        return assemble(path, sl);
    } catch (const std::exception &e) {
        return hg_fail("%s: %s", path, e.what()), nullptr;
    } catch (...) {
        return hg_fail("%s: the DICOM reader failed", path), nullptr;
    }
}
