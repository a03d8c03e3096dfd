//! Structural mutants of the shipped model's graph, re-sealed: what a
//! stranger could hand over as a valid, sealed file. Each mutant edits the
//! graph as a graph (an extra output, a node of any operator, a huge stored
//! tensor, an operator swapped, an input rewired), not as bytes, so that it
//! parses and tests the contract rather than the seal.

use prost::Message;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tract_onnx::pb::{tensor_proto, ModelProto, NodeProto, TensorProto, ValueInfoProto};

/// Operators a mutant's node may take: the exporter's, and some that make
/// large tensors from small inputs or loop.
const OPS: [&str; 14] = [
    "Add",
    "Concat",
    "Expand",
    "Range",
    "Reshape",
    "Mul",
    "Gather",
    "Identity",
    "Transpose",
    "ConstantOfShape",
    "Tile",
    "Loop",
    "Resize",
    "Pad",
];

/// A sealed mutant of the unsealed graph `body` (None when it does not decode).
pub fn mutant(body: &[u8], rng: &mut ChaCha8Rng) -> Option<Vec<u8>> {
    let mut model = ModelProto::decode(body).ok()?;
    let graph = model.graph.as_mut()?;
    let mut values: Vec<String> = graph.input.iter().map(|i| i.name.clone()).collect();
    values.extend(graph.initializer.iter().map(|t| t.name.clone()));
    values.extend(graph.node.iter().flat_map(|n| n.output.clone()));
    let pick = |rng: &mut ChaCha8Rng| values.choose(rng).cloned().unwrap_or_default();
    let big = |rng: &mut ChaCha8Rng| -> Vec<i64> {
        (0..rng.gen_range(1..4))
            .map(|_| *[1, 64, 20_000, 1 << 31, -1].choose(rng).unwrap())
            .collect()
    };
    for _ in 0..rng.gen_range(1..3) {
        match rng.gen_range(0..5) {
            0 => {
                let name = pick(rng);
                graph.output.push(ValueInfoProto { name, ..Default::default() });
            }
            1 => {
                let shape = format!("mutant_shape_{}", rng.gen::<u32>());
                let dims = big(rng);
                graph.initializer.push(TensorProto {
                    name: shape.clone(),
                    dims: vec![dims.len() as i64],
                    data_type: tensor_proto::DataType::Int64 as i32,
                    int64_data: dims,
                    ..Default::default()
                });
                let op = OPS.choose(rng).unwrap().to_string();
                let inputs = match rng.gen_range(0..3) {
                    0 => vec![shape],
                    1 => vec![pick(rng), shape],
                    _ => vec![pick(rng), pick(rng), pick(rng)],
                };
                let out = format!("mutant_{}", rng.gen::<u32>());
                let at = rng.gen_range(0..=graph.node.len());
                graph.node.insert(
                    at,
                    NodeProto {
                        op_type: op,
                        name: out.clone(),
                        input: inputs,
                        output: vec![out.clone()],
                        ..Default::default()
                    },
                );
                // Sometimes wired into a later node, so it is on the path.
                if rng.gen_bool(0.5) && at + 1 < graph.node.len() {
                    let later = rng.gen_range(at + 1..graph.node.len());
                    if let Some(i) = graph.node[later].input.first_mut() {
                        *i = out;
                    }
                }
            }
            2 => graph.initializer.push(TensorProto {
                name: format!("mutant_tensor_{}", rng.gen::<u32>()),
                dims: big(rng),
                data_type: tensor_proto::DataType::Float as i32,
                ..Default::default()
            }),
            3 if !graph.node.is_empty() => {
                let i = rng.gen_range(0..graph.node.len());
                graph.node[i].op_type = OPS.choose(rng).unwrap().to_string();
            }
            _ if !graph.node.is_empty() => {
                let i = rng.gen_range(0..graph.node.len());
                let n = graph.node[i].input.len();
                if n > 0 {
                    graph.node[i].input[rng.gen_range(0..n)] = pick(rng);
                }
            }
            _ => {}
        }
    }
    icrl_model_file::integrity::seal(&model.encode_to_vec()).ok()
}
