#!/usr/bin/python3
"""Seeds added for issue 20 (run once from the project root with /usr/bin/python3): checkpoints
with per-tensor CRC-32 metadata for the harnesses' model (fuzz_checkpoint.c: enc.conv.weight
(2, 3), head.bias (4), Adam, rng), and the same broken in the ways the readers now refuse;
the text and NIfTI readers' seeds are copies of tests/bad_inputs/ files."""
import json, shutil, struct, zlib
import numpy as np

def st(path, tensors, meta, dup_meta=None, flip=None):
    header, data = {}, b""
    for name, arr in tensors:
        b = arr.astype("<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [len(data), len(data) + len(b)]}
        meta = dict(meta, **{"crc32." + name: "%08x" % zlib.crc32(b)})
        data += b
    h = json.dumps({"__metadata__": meta, **header}, separators=(",", ":"))
    if dup_meta: h = h.replace('"__metadata__":{', '"__metadata__":{%s,' % dup_meta, 1)
    h = h.encode(); h += b" " * (-len(h) % 8)
    raw = bytearray(struct.pack("<Q", len(h)) + h + data)
    if flip is not None: raw[8 + len(h) + flip] ^= 0x08
    open(path, "wb").write(bytes(raw))

w, b = np.arange(6, dtype=np.float32).reshape(2, 3) * 0.25, np.ones(4, np.float32)
ts = [("enc.conv.weight", w), ("head.bias", b), ("adam.m.enc.conv.weight", w * 0), ("adam.m.head.bias", b * 0),
      ("adam.v.enc.conv.weight", w * 0 + 1e-3), ("adam.v.head.bias", b * 0 + 1e-3)]
meta = {"format": "hexgrad-checkpoint-1", "rng": "0000000000000001 0000000000000002 0000000000000003 0000000000000004",
        "adam.step": "3", "adam.lr": "0.001", "adam.beta1": "0.9", "adam.beta2": "0.999", "adam.eps": "1e-08",
        "adam.weight_decay": "0"}
for d in ["checkpoint", "safetensors"]:
    st(f"tests/fuzz/{d}/seed-crc.safetensors", ts, meta)
    st(f"tests/fuzz/{d}/seed-crc-flipped-bit.safetensors", ts, meta, flip=5)
    st(f"tests/fuzz/{d}/seed-dup-metadata-key.safetensors", ts, meta, dup_meta='"adam.step":"1"')
st("tests/fuzz/checkpoint/seed-nan-weight.safetensors", [(n, a.copy()) for n, a in ts][:1] + [("head.bias", np.array([1, np.nan, 1, 1], np.float32))] + ts[2:], meta)
st("tests/fuzz/checkpoint/seed-negative-second-moment.safetensors", ts[:4] + [("adam.v.enc.conv.weight", w * 0 - 1)] + ts[5:], meta)
st("tests/fuzz/checkpoint/seed-adam-step-overflow.safetensors", ts, dict(meta, **{"adam.step": "99999999999999999999"}))
st("tests/fuzz/checkpoint/seed-adam-step-negative.safetensors", ts, dict(meta, **{"adam.step": "-5"}))
copies = {"inp": ["inp_nul.inp", "inp_control_byte.inp", "inp_generate_bomb.inp", "inp_generate_many.inp",
                  "inp_set_of_sets.inp", "inp_surface_bomb.inp"],
          "vtk": ["vtk_nul.vtk", "vtk_nul_title.vtk", "vtk_binary_garbage.vtk"],
          "vtu": ["vtu_nul.vtu", "vtu_control_byte.vtu"],
          "nifti": ["gz_bad_crc.nii.gz", "gz_bad_length.nii.gz", "gz_corrupt_deflate.nii.gz", "gz_truncated.nii.gz",
                    "gz_huge_dims.nii.gz", "f64_beyond_float32.nii", "int16_huge_slope.nii", "int16_inf_slope.nii",
                    "voxel_tiny_pixdim.nii", "voxel_tiny_sform.nii", "voxel_tiny_qform.nii", "vox_offset_nan.nii",
                    "magic_pair.nii"],
          "config": ["config_nul.json", "config_duplicate.json", "config_trailing.json"],
          "landmarks": ["landmarks_nul.json", "landmarks_duplicate.json", "landmarks_control_byte.json"]}
for d, files in copies.items():
    for f in files: shutil.copy(f"tests/bad_inputs/{f}", f"tests/fuzz/{d}/seed-{f.replace('.', '-', f.count('.') - 1)}")
shutil.copy("tests/bad_inputs/data_duplicate_manifest/manifest.json", "tests/fuzz/manifest/seed-duplicate-key.json")
shutil.copy("tests/bad_inputs/data_nul_manifest/manifest.json", "tests/fuzz/manifest/seed-nul.json")
