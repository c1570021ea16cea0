// DICOM series -> volume through GDCM (C++, behind the C interface of mesh/dicom.h).
// GDCM decodes each file (every transfer syntax Debian's build supports: raw, JPEG, JPEG-LS,
// JPEG 2000, RLE) and gives its geometry; the series checks and the ordering are ours.
#include "mesh/dicom.h"

#include <gdcmDirectory.h>
#include <gdcmImageReader.h>
#include <gdcmStringFilter.h>
#include <gdcmSystem.h>
#include <gdcmTrace.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

extern "C" {
#include "tensor/error.h"
}

namespace {

struct slice {
    std::string path;
    std::string series;
    std::vector<float> values;  // rows x columns, row-major (column index fastest)
    unsigned rows = 0, cols = 0;
    double ipp[3] = {0, 0, 0}, iop[6] = {0, 0, 0, 0, 0, 0}, spacing[3] = {1, 1, 1};
    double pos = 0;             // ipp . n
    std::string tilt;           // GantryDetectorTilt as written ("" if absent)
    double thickness = 0;       // SliceThickness (0 if absent): dz of a one-slice volume
};

std::string trimmed(std::string s) {
    while (!s.empty() && (s.back() == ' ' || s.back() == '\0')) s.pop_back();
    return s;
}

// Stored values -> slope * v + intercept, for the scalar types CT uses.
template <class T>
void rescale(const char *buf, size_t n, double slope, double inter, std::vector<float> &out) {
    out.resize(n);
    for (size_t t = 0; t < n; t++) {
        T v;
        std::memcpy(&v, buf + t * sizeof(T), sizeof(T));
        out[t] = (float)(slope * (double)v + inter);
    }
}

// One file -> slice; 0 or -1 (hg_fail naming the file).
int read_slice(const std::string &path, slice &s) {
    gdcm::ImageReader r;
    r.SetFileName(path.c_str());
    if (!r.Read()) return hg_fail("%s: not a DICOM image (GDCM cannot read it)", path.c_str());
    const gdcm::Image &img = r.GetImage();
    const gdcm::PixelFormat &pf = img.GetPixelFormat();
    if (pf.GetSamplesPerPixel() != 1)
        return hg_fail("%s: %u samples per pixel (colour): a CT slice has one", path.c_str(), pf.GetSamplesPerPixel());
    if (img.GetNumberOfDimensions() == 3 && img.GetDimension(2) > 1)
        return hg_fail("%s: a multi-frame image (%u frames): give a series of single-frame files",
                       path.c_str(), img.GetDimension(2));
    s.path = path;
    s.cols = img.GetDimension(0);
    s.rows = img.GetDimension(1);
    if (s.cols == 0 || s.rows == 0) return hg_fail("%s: empty image", path.c_str());
    for (int d = 0; d < 3; d++) s.ipp[d] = img.GetOrigin(d), s.spacing[d] = img.GetSpacing(d);
    for (int d = 0; d < 6; d++) s.iop[d] = img.GetDirectionCosines(d);
    for (double v : s.ipp)
        if (!std::isfinite(v)) return hg_fail("%s: ImagePositionPatient is not finite", path.c_str());
    const double *r_ = s.iop, *c_ = s.iop + 3;
    double rr = r_[0] * r_[0] + r_[1] * r_[1] + r_[2] * r_[2], cc = c_[0] * c_[0] + c_[1] * c_[1] + c_[2] * c_[2];
    double rc = r_[0] * c_[0] + r_[1] * c_[1] + r_[2] * c_[2];
    if (!(std::fabs(rr - 1) < 1e-3 && std::fabs(cc - 1) < 1e-3 && std::fabs(rc) < 1e-3))
        return hg_fail("%s: ImageOrientationPatient (%g %g %g %g %g %g) is not two orthonormal directions",
                       path.c_str(), r_[0], r_[1], r_[2], c_[0], c_[1], c_[2]);
    if (!(s.spacing[0] > 0 && s.spacing[1] > 0 && std::isfinite(s.spacing[0]) && std::isfinite(s.spacing[1])))
        return hg_fail("%s: pixel spacing %g x %g mm", path.c_str(), s.spacing[1], s.spacing[0]);
    double slope = img.GetSlope(), inter = img.GetIntercept();
    if (!std::isfinite(slope) || !std::isfinite(inter) || slope == 0)
        return hg_fail("%s: rescale slope %g, intercept %g", path.c_str(), slope, inter);
    std::vector<char> buf(img.GetBufferLength());
    if (buf.empty() || !img.GetBuffer(buf.data())) return hg_fail("%s: cannot decode the pixel data", path.c_str());
    size_t n = (size_t)s.rows * s.cols;
    size_t bytes = 0;
    switch (pf.GetScalarType()) {
        case gdcm::PixelFormat::UINT8: bytes = 1; break;
        case gdcm::PixelFormat::INT8: bytes = 1; break;
        case gdcm::PixelFormat::UINT16: bytes = 2; break;
        case gdcm::PixelFormat::INT16: bytes = 2; break;
        case gdcm::PixelFormat::UINT32: bytes = 4; break;
        case gdcm::PixelFormat::INT32: bytes = 4; break;
        case gdcm::PixelFormat::FLOAT32: bytes = 4; break;
        case gdcm::PixelFormat::FLOAT64: bytes = 8; break;
        default: return hg_fail("%s: pixel type %s is not supported", path.c_str(), pf.GetScalarTypeAsString());
    }
    if (buf.size() < n * bytes) return hg_fail("%s: pixel data shorter than %u x %u", path.c_str(), s.rows, s.cols);
    switch (pf.GetScalarType()) {
        case gdcm::PixelFormat::UINT8: rescale<uint8_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::INT8: rescale<int8_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::UINT16: rescale<uint16_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::INT16: rescale<int16_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::UINT32: rescale<uint32_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::INT32: rescale<int32_t>(buf.data(), n, slope, inter, s.values); break;
        case gdcm::PixelFormat::FLOAT32: rescale<float>(buf.data(), n, slope, inter, s.values); break;
        default: rescale<double>(buf.data(), n, slope, inter, s.values); break;
    }
    gdcm::StringFilter sf;
    sf.SetFile(r.GetFile());
    s.series = trimmed(sf.ToString(gdcm::Tag(0x0020, 0x000e)));
    s.tilt = trimmed(sf.ToString(gdcm::Tag(0x0018, 0x1120)));
    std::string th = trimmed(sf.ToString(gdcm::Tag(0x0018, 0x0050)));
    s.thickness = th.empty() ? 0 : std::strtod(th.c_str(), nullptr);
    return 0;
}

void cross(const double a[3], const double b[3], double c[3]) {
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

// The files of a series folder, in name order (only for deterministic messages).
int list_folder(const char *dir, std::vector<std::string> &files) {
    gdcm::Directory d;
    d.Load(dir, false);
    for (const std::string &f : d.GetFilenames()) {
        std::string base = f.substr(f.find_last_of('/') + 1);
        if (base.empty() || base[0] == '.' || base == "DICOMDIR") continue;
        files.push_back(f);
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) return hg_fail("%s: no DICOM files in the folder", dir);
    return 0;
}

// The checks of mesh/dicom.h, then the volume. slices: read, any order.
volume *assemble(const char *where, std::vector<slice> &sl) {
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
    cross(a.iop, a.iop + 3, n);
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
    volume *v = volume_new(a.cols, a.rows, (int64_t)sl.size());
    if (!v) return hg_fail("%s: %s", where, hg_error()), nullptr;
    size_t plane = (size_t)a.rows * a.cols;
    for (size_t k = 0; k < sl.size(); k++) std::memcpy(v->data + k * plane, sl[k].values.data(), plane * sizeof(float));
    // LPS voxel -> patient, then x and y negated (RAS). GDCM's spacing: [0] between columns
    // (along r), [1] between rows (along c).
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

extern "C" int volume_is_dicom(const char *path) {
    if (!path) return 0;
    if (gdcm::System::FileIsDirectory(path)) return 1;
    FILE *f = std::fopen(path, "rb");
    if (!f) return 0;
    char head[132];
    size_t got = std::fread(head, 1, sizeof head, f);
    std::fclose(f);
    return got == sizeof head && !std::memcmp(head + 128, "DICM", 4);
}

extern "C" volume *volume_read_dicom(const char *path) {
    if (!path) return hg_fail("volume_read_dicom: no path"), nullptr;
    // GDCM's own warnings and errors would print beside our one-line message
    gdcm::Trace::SetWarning(false);
    gdcm::Trace::SetError(false);
    gdcm::Trace::SetDebug(false);
    try {
        std::vector<std::string> files;
        if (gdcm::System::FileIsDirectory(path)) {
            if (list_folder(path, files)) return nullptr;
        } else {
            if (!gdcm::System::FileExists(path)) return hg_fail("%s: no such file or folder", path), nullptr;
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
