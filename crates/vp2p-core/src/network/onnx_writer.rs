//! A minimal ONNX file writer (protobuf by hand): graphs of `Identity` nodes with declared
//! inputs, outputs and metadata. Enough to make models that load in ONNX Runtime but break the
//! export contract, for tests and diagnostics, without Python.

use super::contract::{DType, Dim};

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn field_varint(out: &mut Vec<u8>, field: u32, v: u64) {
    varint(out, (field as u64) << 3);
    varint(out, v);
}

fn field_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    varint(out, ((field as u64) << 3) | 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn value_info(name: &str, dtype: &DType, dims: &[Dim]) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims {
        let mut dim = Vec::new();
        match d {
            Dim::Fixed(n) => field_varint(&mut dim, 1, *n),
            Dim::Symbolic(s) => field_bytes(&mut dim, 2, s.as_bytes()),
        }
        field_bytes(&mut shape, 1, &dim);
    }
    let mut tensor = Vec::new();
    let elem = match dtype {
        DType::F32 => 1,
        DType::I64 => 7,
        DType::Other(_) => 11, // double
    };
    field_varint(&mut tensor, 1, elem);
    field_bytes(&mut tensor, 2, &shape);
    let mut ty = Vec::new();
    field_bytes(&mut ty, 1, &tensor);
    let mut vi = Vec::new();
    field_bytes(&mut vi, 1, name.as_bytes());
    field_bytes(&mut vi, 2, &ty);
    vi
}

/// An ONNX model (IR 8, opset 17) whose output `k` is `Identity(inputs[outputs[k].1])`, named
/// `outputs[k].0`, with the given metadata.
pub fn identity_model(
    inputs: &[(&str, DType, Vec<Dim>)],
    outputs: &[(&str, usize)],
    metadata: &[(&str, &str)],
) -> Vec<u8> {
    let mut graph = Vec::new();
    for (k, (out, from)) in outputs.iter().enumerate() {
        let mut node = Vec::new();
        field_bytes(&mut node, 1, inputs[*from].0.as_bytes());
        field_bytes(&mut node, 2, out.as_bytes());
        field_bytes(&mut node, 3, format!("identity{k}").as_bytes());
        field_bytes(&mut node, 4, b"Identity");
        field_bytes(&mut graph, 1, &node);
    }
    field_bytes(&mut graph, 2, b"handmade");
    for (name, dtype, dims) in inputs {
        field_bytes(&mut graph, 11, &value_info(name, dtype, dims));
    }
    for (out, from) in outputs {
        let (_, dtype, dims) = &inputs[*from];
        field_bytes(&mut graph, 12, &value_info(out, dtype, dims));
    }
    let mut model = Vec::new();
    field_varint(&mut model, 1, 8);
    field_bytes(&mut model, 2, b"vp2p-onnx-writer");
    field_bytes(&mut model, 7, &graph);
    let mut opset = Vec::new();
    field_bytes(&mut opset, 1, b"");
    field_varint(&mut opset, 2, 17);
    field_bytes(&mut model, 8, &opset);
    for (k, v) in metadata {
        let mut e = Vec::new();
        field_bytes(&mut e, 1, k.as_bytes());
        field_bytes(&mut e, 2, v.as_bytes());
        field_bytes(&mut model, 14, &e);
    }
    model
}
