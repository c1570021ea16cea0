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

# -- issue 20: corrupt gzip streams, bombs, values beyond float32, absurd voxel sizes
import zlib
def gz(name, raw, edit=None):
    z = bytearray(gzip.compress(bytes(raw), mtime=0))
    if edit: edit(z)
    open(name, "wb").write(bytes(z))
def nii_bytes(data, affine=np.eye(4), edit=None):
    img = nib.Nifti1Image(data, affine)
    raw = bytearray(img.header.binaryblock) + b"\0" * 4 + data.tobytes(order="F")
    raw[108:112] = struct.pack("<f", 352.0)
    if edit: edit(raw)
    return raw
ok = nii_bytes(vol)
def flip_crc(z): z[-8] ^= 0x01                                      # the gzip trailer's CRC32
gz("gz_bad_crc.nii.gz", ok, edit=flip_crc)
def flip_isize(z): z[-1] ^= 0x01                                    # the trailer's length
gz("gz_bad_length.nii.gz", ok, edit=flip_isize)
def flip_data(z): z[40] ^= 0xff                                     # inside the deflate stream
gz("gz_corrupt_deflate.nii.gz", ok, edit=flip_data)
open("gz_truncated.nii.gz", "wb").write(gzip.compress(bytes(ok), mtime=0)[:-30])
# a header of 1024^3 uint8 voxels (1 GiB) over a stream of zeros: refused by its header
def dims_1024(r):
    r[40:48] = struct.pack("<hhhh", 3, 1024, 1024, 1024); r[70:74] = struct.pack("<hh", 2, 8)
big = nii_bytes(vol, edit=dims_1024)[:352] + b"\0" * (16 << 20)
gz("gz_bomb_dims.nii.gz", big)
# a valid 4^3 image whose gzip stream goes on with 64 MiB of zeros
gz("gz_bomb_trailing.nii.gz", ok + b"\0" * (64 << 20))
# float64 voxel 1e300: beyond float32
v64 = vol.astype(np.float64); v64[2, 1, 0] = 1e300
open("f64_beyond_float32.nii", "wb").write(bytes(nii_bytes(v64)))
# int16 with scl_slope 1e38: 1e38 x 7 overflows float32
i16 = (np.arange(64).reshape(4, 4, 4) % 9).astype(np.int16)
def slope(val, inter=0.0):
    return lambda r: r.__setitem__(slice(112, 120), struct.pack("<ff", val, inter))
open("int16_huge_slope.nii", "wb").write(bytes(nii_bytes(i16, edit=slope(1e38))))
open("int16_inf_slope.nii", "wb").write(bytes(nii_bytes(i16, edit=slope(float("inf")))))
open("int16_inf_inter.nii", "wb").write(bytes(nii_bytes(i16, edit=slope(1.0, float("-inf")))))
# voxel sizes 1e-30: in pixdim (no sform, no qform), in the sform, in the qform
def pixdim_tiny(r):
    r[76:92] = struct.pack("<ffff", 1, 1e-30, 1, 1)
    r[252:256] = struct.pack("<hh", 0, 0)                            # qform_code, sform_code
open("voxel_tiny_pixdim.nii", "wb").write(bytes(nii_bytes(vol, edit=pixdim_tiny)))
tiny = np.diag([1e-30, 1, 1, 1])
def sform_only(r): r[252:254] = struct.pack("<h", 0)
open("voxel_tiny_sform.nii", "wb").write(bytes(nii_bytes(vol, affine=tiny, edit=sform_only)))
def qform_only(r):
    r[252:256] = struct.pack("<hh", 1, 0); r[80:84] = struct.pack("<f", 1e-30)  # qform 1, sform 0
open("voxel_tiny_qform.nii", "wb").write(bytes(nii_bytes(vol, edit=qform_only)))
open("voxel_huge_sform.nii.gz", "wb").write(gzip.compress(bytes(nii_bytes(vol, affine=np.diag([1, 1e9, 1, 1]), edit=sform_only)), mtime=0))
# vox_offset NaN, and 2^40 (libniftiio casts it to int unchecked)
open("vox_offset_nan.nii", "wb").write(bytes(nii_bytes(vol, edit=lambda r: r.__setitem__(slice(108, 112), struct.pack("<f", float("nan"))))))
open("vox_offset_huge.nii", "wb").write(bytes(nii_bytes(vol, edit=lambda r: r.__setitem__(slice(108, 112), struct.pack("<f", 2.0 ** 40)))))
# 32767^3 float64 (2^48 bytes: 64-bit sizes) in a gzip stream of the header alone
def dims_max(r):
    r[40:48] = struct.pack("<hhhh", 3, 32767, 32767, 32767); r[70:74] = struct.pack("<hh", 64, 64)
gz("gz_huge_dims.nii.gz", nii_bytes(vol, edit=dims_max)[:352])
# an ANALYZE / .hdr+.img header (magic "ni1")
open("magic_pair.nii", "wb").write(bytes(nii_bytes(vol, edit=lambda r: r.__setitem__(slice(344, 348), b"ni1\0"))))

# -- issue 20: binary bytes in an .inp, set members beyond what the file can define
deck = ("*NODE\n" + "".join(f"{i + 1}, {i % 2}.0, {i // 2 % 2}.0, {i // 4}.0\n" for i in range(12)) +
        "*ELEMENT, TYPE=C3D8, ELSET=EALL\n1, 1, 2, 4, 3, 5, 6, 8, 7\n2, 5, 6, 8, 7, 9, 10, 12, 11\n")
open("inp_nul.inp", "wb").write(deck.replace("\n2, 5", "\n\0" + "2, 5").encode())    # NUL before element 2
open("inp_control_byte.inp", "wb").write(("*HEADING\nmesh \x1b[31m red\n" + deck).encode())
open("inp_generate_bomb.inp", "w").write(deck + "*ELSET, ELSET=BIG, GENERATE\n1, 100000000\n")
open("inp_generate_bomb3.inp", "w").write(deck + "".join(f"*ELSET, ELSET=B{k}, GENERATE\n1, 100000000\n" for k in range(3)))
# each range alone is small, together they make more members than the file has bytes
open("inp_generate_many.inp", "w").write(deck + "".join(f"*ELSET, ELSET=G{k}, GENERATE\n1, 300\n" for k in range(4)))
# sets of sets: each level lists the previous one 60 times (60^5 members from a small file)
sets = "*ELSET, ELSET=L0\n1, 2\n" + "".join(f"*ELSET, ELSET=L{k + 1}\n" + ", ".join([f"L{k}"] * 60) + "\n" for k in range(5))
open("inp_set_of_sets.inp", "w").write(deck + sets)
surf = "*SURFACE, NAME=S, TYPE=ELEMENT\n" + "EALL, S1\n" * 400
open("inp_surface_bomb.inp", "w").write(deck + "*ELSET, ELSET=E2\n" + ", ".join(["EALL"] * 60) + "\n" + surf.replace("EALL", "E2"))

# -- issue 20: binary bytes in VTK text
tri = ("# vtk DataFile Version 3.0\ntri\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\n"
       "POLYGONS 1 4\n3 0 1 2\n")
open("vtk_nul.vtk", "wb").write(tri.replace("1 0 0 0 1 0", "1.5\0 0 0 0 1 0").encode())   # "1.5\0" read as 1.5
open("vtk_nul_title.vtk", "wb").write(tri.replace("\ntri\n", "\ntr\0i\n").encode())
# BINARY: big-endian floats, then a keyword made of control bytes
pts = struct.pack(">9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
open("vtk_binary_garbage.vtk", "wb").write(b"# vtk DataFile Version 3.0\ntri\nBINARY\nDATASET POLYDATA\nPOINTS 3 float\n" +
                                           pts + b"\n\x01\x02\x03 1 4\n")
vtu = ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
       ' <UnstructuredGrid>\n  <Piece NumberOfPoints="3" NumberOfCells="1">\n'
       '   <Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">0 0 0 1 0 0 0 1 0</DataArray></Points>\n'
       '   <Cells><DataArray type="Int64" Name="connectivity" format="ascii">0 1 2</DataArray>\n'
       '    <DataArray type="Int64" Name="offsets" format="ascii">3</DataArray>\n'
       '    <DataArray type="UInt8" Name="types" format="ascii">5</DataArray></Cells>\n'
       '  </Piece>\n </UnstructuredGrid>\n</VTKFile>\n')
open("vtu_nul.vtu", "wb").write(vtu.replace("0 1 2</DataArray>", "0 1 2\0</DataArray>").encode())
open("vtu_control_byte.vtu", "wb").write(vtu.replace('version="0.1"', 'version="0.1\x07"').encode())

# -- issue 20: JSON with binary bytes, duplicate keys, collinear landmarks
lm = '{"landmarks": {"commissure1": [10, 0, 0], "commissure2": [-5, 8.66, 0], "commissure3": [-5, -8.66, 0]}}'
open("landmarks_nul.json", "wb").write((lm + "\0 trailing garbage").encode())
open("landmarks_duplicate.json", "w").write(lm.replace('"commissure2"', '"commissure1": [1, 2, 3], "commissure2"'))
open("landmarks_collinear.json", "w").write('{"landmarks": {"commissure1": [0, 0, 0], "commissure2": [1, 1, 1], "commissure3": [2, 2, 2]}}')
open("landmarks_control_byte.json", "w").write(lm.replace("commissure3", "commissure\x033"))
open("config_nul.json", "wb").write(b'{"epochs": 2}\0{"lr": -1}')
open("config_duplicate.json", "w").write('{"lr": 0.001,\n "lr": 0.1}')
open("config_trailing.json", "w").write('{"lr": 0.001}\n{"epochs": 3}\n')
os.makedirs("data_duplicate_manifest", exist_ok=True)
open("data_duplicate_manifest/manifest.json", "w").write('{"cases": [], "cases": [{"name": "c0", "split": "train"}]}')
os.makedirs("data_nul_manifest", exist_ok=True)
open("data_nul_manifest/manifest.json", "wb").write(b'{"cases": [\0]}')
# appended raw data at a negative offset (the reader formed a pointer before its buffer)
app = vtu.replace('format="ascii">0 0 0 1 0 0 0 1 0</DataArray>', 'format="appended" offset="-4096"/>')
app = app.replace("</VTKFile>", '<AppendedData encoding="raw">_' + "\0" * 8 + "</AppendedData>\n</VTKFile>")
open("vtu_negative_offset.vtu", "wb").write(app.encode())
