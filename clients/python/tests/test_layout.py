"""The ctypes mirrors against the Rust layout (`skelstream
protocol-layout`): every type, field offset, field type and capacity."""

import ctypes
import json
import subprocess

import skelstream


def rust_layout(binary):
    out = subprocess.run([binary, "protocol-layout"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def test_the_mirrors_are_the_rust_layout(binary):
    skelstream.check_layout(binary)
    rust = rust_layout(binary)
    assert len(rust["types"]) == len(skelstream.MESSAGES)
    assert rust["capacities"]["MAX_DOF"] == skelstream.MAX_DOF


def test_a_field_of_another_type_at_the_same_offset_is_found(binary):
    # A u32 turned f32 keeps every size and offset: the type is what tells.
    class Pose(ctypes.Structure):
        _fields_ = [(n, ctypes.c_float if n == "dof" else t) for n, t in skelstream.Pose._fields_]

    assert ctypes.sizeof(Pose) == ctypes.sizeof(skelstream.Pose)
    mine = skelstream.layout()
    mine["types"]["skelstream::Pose/v3"]["fields"]["dof"]["type"] = \
        skelstream.rust_type(dict(Pose._fields_)["dof"])
    diff = skelstream.layout_differences(rust_layout(binary), mine)
    assert diff == ["skelstream::Pose/v3.dof: Python {'offset': 136, 'type': 'f32'}, "
                    "Rust {'offset': 136, 'type': 'u32'}"], diff


def test_a_capacity_that_differs_is_found(binary):
    mine = skelstream.layout()
    mine["capacities"]["MAX_POINTS"] += 1
    diff = skelstream.layout_differences(rust_layout(binary), mine)
    assert len(diff) == 1 and diff[0].startswith("MAX_POINTS"), diff


def test_rust_types_of_ctypes():
    assert skelstream.rust_type(ctypes.c_uint64) == "u64"
    assert skelstream.rust_type(ctypes.c_float) == "f32"
    assert skelstream.rust_type((ctypes.c_double * 2) * 16) == "[[f64; 2]; 16]"
    assert skelstream.rust_type(skelstream.Stamp * 4) == "[Stamp; 4]"
