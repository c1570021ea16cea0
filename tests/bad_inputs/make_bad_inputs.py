#!/usr/bin/python3
"""Writes the binary members of tests/bad_inputs/ (run once from this folder with
/usr/bin/python3; the text ones are written by hand). Each file is broken in one way."""
import json, struct
import numpy as np, nibabel as nib

def nii(name, data, affine=np.eye(4), dtype=None, edit=None, cut=None):
    img = nib.Nifti1Image(data if dtype is None else data.astype(dtype), affine)
    raw = bytearray(img.header.binaryblock) + b"\0" * 4 + data.astype(dtype or data.dtype).tobytes(order="F")
    raw[108:112] = struct.pack("<f", 352.0)                          # vox_offset: data after the header
    if edit: edit(raw)
    if cut: raw = raw[:cut]
    open(name, "wb").write(bytes(raw))

vol = np.random.default_rng(0).random((4, 4, 4)).astype(np.float32)
nii("truncated.nii", vol, cut=352 + 100)                            # data block cut short
nii("datatype_rgb.nii", vol, edit=lambda r: r.__setitem__(slice(70, 74), struct.pack("<hh", 128, 24)))
nii("datatype_bogus.nii", vol, edit=lambda r: r.__setitem__(slice(70, 74), struct.pack("<hh", 999, 32)))
nii("four_d.nii", np.zeros((4, 4, 4, 3), np.float32))               # a time series
nii("zero_dim.nii", vol, edit=lambda r: r.__setitem__(slice(42, 44), struct.pack("<h", 0)))   # nx = 0
nii("huge_dims.nii", vol, edit=lambda r: r.__setitem__(slice(42, 48), struct.pack("<hhh", 32767, 32767, 32767)))
bad = np.eye(4); bad[0, 3] = np.nan
def nan_sform(r):  # srow_x[3] = NaN, sform_code = 1
    r[254:256] = struct.pack("<h", 1); r[292:296] = struct.pack("<f", float("nan"))
nii("nan_affine.nii", vol, edit=nan_sform)
nii("bad_sizeof_hdr.nii", vol, edit=lambda r: r.__setitem__(slice(0, 4), struct.pack("<i", 1234)))
open("not_gzip.nii.gz", "wb").write(b"this is not a gzip stream\n" * 8)
open("empty.nii", "wb").write(b"")
nii("ok_4cube.nii", vol)                                            # valid, but 4^3 voxels

def st(name, header, data=b"", n=None):
    h = json.dumps(header).encode() if not isinstance(header, bytes) else header
    open(name, "wb").write(struct.pack("<Q", len(h) if n is None else n) + h + data)
meta = {"format": "hexgrad-checkpoint-1"}
st("st_huge_header.safetensors", {"__metadata__": meta}, n=1 << 62)
st("st_truncated.safetensors", {"__metadata__": meta, "w": {"dtype": "F32", "shape": [4, 4], "data_offsets": [0, 64]}}, b"\0" * 20)
st("st_overlap.safetensors", {"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
                              "b": {"dtype": "F32", "shape": [2], "data_offsets": [4, 12]}}, b"\0" * 12)
st("st_wrong_dtype.safetensors", {"a": {"dtype": "BF16", "shape": [2], "data_offsets": [0, 4]}}, b"\0" * 4)
st("st_negative_shape.safetensors", {"a": {"dtype": "F32", "shape": [-1, 2], "data_offsets": [0, 8]}}, b"\0" * 8)
st("st_not_json.safetensors", b"{\"a\": [1, 2", b"")
# a valid checkpoint of another model (two small tensors), with a config that says unet 32
cfg = json.dumps({"model": "unet", "reg": "warap", "image_size": 32, "base_filters": 2, "sigma": 4, "squarings": 3})
frame = "1 0 0 -16 0 1 0 -16 0 0 1 -16 0 0 0 1"
st("st_other_model.safetensors", {"__metadata__": {"format": "hexgrad-checkpoint-1", "config": cfg,
                                                   "voxel_to_world": frame},
                                  "enc.weight": {"dtype": "F32", "shape": [2, 3], "data_offsets": [0, 24]}},
   np.arange(6, dtype="<f4").tobytes())
st("st_no_config.safetensors", {"__metadata__": {"format": "hexgrad-checkpoint-1"},
                                "enc.weight": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}}, b"\0" * 8)
# a valve checkpoint whose voxel frame is not finite
st("st_nan_frame.safetensors", {"__metadata__": {"format": "hexgrad-checkpoint-1", "config": cfg,
                                                 "voxel_to_world": frame.replace("-16", "nan")},
                                "enc.weight": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}}, b"\0" * 8)
# a data set whose one image holds an infinite voxel (ground truths: one triangle each)
import gzip, os
os.makedirs("data_inf_voxel/c0", exist_ok=True)
json.dump({"cases": [{"name": "c0", "split": "train"}]}, open("data_inf_voxel/manifest.json", "w"))
img = np.zeros((32, 32, 32), np.float32); img[3, 4, 5] = np.inf
nib.save(nib.Nifti1Image(img, np.eye(4)), "data_inf_voxel/c0/image.nii.gz")
tri = "# vtk DataFile Version 3.0\ntri\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n"
for c in ["wall", "leaflet1", "leaflet2", "leaflet3"]:
    open(f"data_inf_voxel/c0/gt_{c}.vtk", "w").write(tri)
# a NaN voxel (libniftiio alone would read it as 0)
v2 = vol.copy(); v2[1, 2, 3] = np.nan
nii("nan_voxel.nii", v2)
# printf conversions in names (issue 20): the data folder "data_percent%n%s" holds a case
# "c%n%n%n%n" with a valid 4^3 image and no ground truth; its message must name the paths as
# they are (a name used as a format crashed in snprintf)
os.makedirs("data_percent%n%s/c%n%n%n%n", exist_ok=True)
json.dump({"cases": [{"name": "c%n%n%n%n", "split": "train"}]}, open("data_percent%n%s/manifest.json", "w"))
nib.save(nib.Nifti1Image(vol, np.eye(4)), "data_percent%n%s/c%n%n%n%n/image.nii.gz")
