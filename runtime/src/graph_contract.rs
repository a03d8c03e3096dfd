//! The graph held to the model contract before tract reads it, and its plans
//! bounded after. A seal shows that a file is undamaged, not who made it:
//! anyone can re-seal a file. So a model file from a stranger (a download,
//! a file a visitor opens on the web page) must not be able to make the
//! runtime allocate what it likes. Before any tensor is built:
//! - the graph's outputs are exactly the contract's (docs/onnx-contract.md),
//!   so nothing is computed beside them;
//! - every operator is one the exporter writes (an allow-list), so there is
//!   no `ConstantOfShape`, `Tile`, `Loop` or custom domain;
//! - every stored tensor (initializer, `Constant`) holds at most
//!   [`MAX_ELEMENTS`], and exactly the elements its dimensions declare;
//! - a node that computes from constants alone (tract folds it at load: a
//!   folded `Expand` or `Concat` of constants is how a small file becomes a
//!   large tensor) is bounded from its inputs' sizes before it is folded.
//!
//! After planning, every intermediate tensor's shape (symbolic in the
//! context's length) is evaluated at the model's block size and held to
//! [`MAX_ELEMENTS`] too ([`check_plan`]).

use std::collections::{HashMap, HashSet};

use tract_onnx::pb::{ModelProto, TensorProto};
use tract_onnx::prelude::*;

use crate::error::{Error, Result};

/// The most elements one tensor of a model may hold: 2^26 (256 MiB of f32),
/// far above any preset's largest tensor, far below a host's memory.
pub const MAX_ELEMENTS: u64 = 1 << 26;

/// The operators the ICRL exporter writes (trainer/src/export/).
const ALLOWED_OPS: &[&str] = &[
    "Add",
    "Cast",
    "Concat",
    "Constant",
    "Conv",
    "Div",
    "Erf",
    "Exp",
    "Expand",
    "Flatten",
    "Gather",
    "Greater",
    "Identity",
    "MatMul",
    "Mul",
    "Range",
    "ReduceMean",
    "ReduceSum",
    "Relu",
    "Reshape",
    "Shape",
    "Size",
    "Slice",
    "Softmax",
    "Sqrt",
    "Sub",
    "Transpose",
    "Unsqueeze",
    "Where",
];

fn refuse(file: &str, reason: String) -> Error {
    Error::Foreign { path: file.to_string(), reason }
}

/// A stored tensor's element count, from its dimensions alone (nothing is
/// decoded); `None` for a negative or overflowing dimension.
fn elements(t: &TensorProto) -> Option<u64> {
    t.dims.iter().try_fold(1u64, |n, &d| u64::try_from(d).ok().and_then(|d| n.checked_mul(d)))
}

/// The bytes of one element of an ONNX data type stored as `raw_data`
/// (`None`: a type the exporter never stores).
fn element_bytes(data_type: i32) -> Option<u64> {
    Some(match data_type {
        2 | 3 | 9 => 1,       // uint8, int8, bool
        4 | 5 | 10 | 16 => 2, // uint16, int16, float16, bfloat16
        1 | 6 | 12 => 4,      // float, int32, uint32
        7 | 11 | 13 => 8,     // int64, double, uint64
        _ => return None,
    })
}

/// How many elements a stored tensor's data holds, from whichever field
/// holds it (`None`: raw bytes of a type with no fixed size, or not a whole
/// number of elements).
fn stored_elements(t: &TensorProto) -> Option<u64> {
    if !t.raw_data.is_empty() {
        let size = element_bytes(t.data_type)?;
        let len = t.raw_data.len() as u64;
        return len.is_multiple_of(size).then_some(len / size);
    }
    let counts = [
        t.float_data.len(),
        t.int32_data.len(),
        t.int64_data.len(),
        t.double_data.len(),
        t.uint64_data.len(),
        t.string_data.len(),
    ];
    Some(counts.iter().copied().max().unwrap_or(0) as u64)
}

fn bounded(t: &TensorProto, what: &str, file: &str) -> Result<()> {
    match elements(t) {
        // The data must hold exactly the elements the dimensions declare: a
        // tensor declared with elements it does not store (no data at all,
        // external data, a cut payload) is refused here, not handed to
        // tract, whose optimiser reads such a tensor's first element
        // unchecked (a segfault the fuzz harness found).
        Some(n) if n <= MAX_ELEMENTS && stored_elements(t) == Some(n) => Ok(()),
        Some(n) if n <= MAX_ELEMENTS => Err(refuse(
            file,
            format!(
                "{what} {:?} declares dimensions {:?} ({n} elements) but its data holds {}: a tensor must store exactly its elements",
                t.name,
                t.dims,
                stored_elements(t).map_or("no whole number of them".to_string(), |s| s.to_string())
            ),
        )),
        n => Err(refuse(
            file,
            format!(
                "{what} {:?} has dimensions {:?} ({}): more than the {MAX_ELEMENTS} elements a model's tensor may hold",
                t.name,
                t.dims,
                n.map_or("overflowing".to_string(), |n| format!("{n} elements"))
            ),
        )),
    }
}

/// Holds `proto` to the contract: its outputs exactly `outputs`, its
/// operators on the allow-list, its stored tensors bounded, nothing
/// computed from constants alone.
pub fn check_graph(proto: &ModelProto, outputs: &[String], file: &str) -> Result<()> {
    let Some(graph) = proto.graph.as_ref() else {
        return Err(refuse(file, "no graph".into()));
    };
    let declared: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
    if let Some(extra) = declared.iter().find(|d| !outputs.iter().any(|o| o == *d)) {
        return Err(refuse(
            file,
            format!("the graph has an output {extra:?} that the contract does not name (outputs: {outputs:?})"),
        ));
    }
    if let Some(missing) = outputs.iter().find(|o| !declared.contains(&o.as_str())) {
        return Err(refuse(file, format!("the graph has no output {missing:?}")));
    }
    for t in &graph.initializer {
        bounded(t, "the initializer", file)?;
    }
    // Values computed from the graph's inputs, in node order (ONNX nodes are
    // topologically sorted); the others are constants, with their sizes.
    let mut dynamic: HashSet<&str> = graph.input.iter().map(|i| i.name.as_str()).collect();
    let mut sizes: HashMap<&str, u64> = HashMap::new();
    let mut stored: HashMap<&str, &TensorProto> = HashMap::new();
    for init in &graph.initializer {
        dynamic.remove(init.name.as_str());
        sizes.insert(init.name.as_str(), elements(init).unwrap_or(u64::MAX));
        stored.insert(init.name.as_str(), init);
    }
    for node in &graph.node {
        let op = node.op_type.as_str();
        let label = if node.name.is_empty() { op } else { node.name.as_str() };
        if !(node.domain.is_empty() || node.domain == "ai.onnx") || !ALLOWED_OPS.contains(&op) {
            let domain = if node.domain.is_empty() {
                String::new()
            } else {
                format!(" (domain {:?})", node.domain)
            };
            return Err(refuse(
                file,
                format!("node {label:?} is a {op}{domain}, an operator the exporter never writes: refused before it runs"),
            ));
        }
        if node.input.iter().any(|i| dynamic.contains(i.as_str())) {
            dynamic.extend(node.output.iter().map(String::as_str));
            continue;
        }
        let size = if op == "Constant" {
            let t = node.attribute.iter().find_map(|a| a.t.as_ref());
            if let Some(t) = t {
                bounded(t, "the constant", file)?;
                for o in &node.output {
                    stored.insert(o.as_str(), t);
                }
            }
            t.and_then(elements).unwrap_or(1)
        } else {
            folded_size(op, &node.input, &sizes, &stored).ok_or_else(|| {
                refuse(
                    file,
                    format!("node {label:?} ({op}) computes from constants alone a tensor whose size its stored inputs do not fix: the exporter never writes such a node"),
                )
            })?
        };
        if size > MAX_ELEMENTS {
            return Err(refuse(
                file,
                format!("node {label:?} ({op}) computes from constants alone a tensor of up to {size} elements, folded at load: more than the {MAX_ELEMENTS} a model's tensor may hold"),
            ));
        }
        for o in &node.output {
            sizes.insert(o.as_str(), size);
        }
    }
    Ok(())
}

/// The integer values of a stored tensor (an initializer or `Constant`).
fn int_values(t: &TensorProto) -> Option<Vec<i64>> {
    if !t.int64_data.is_empty() {
        return Some(t.int64_data.clone());
    }
    if t.data_type == tract_onnx::pb::tensor_proto::DataType::Int64 as i32 {
        let raw = &t.raw_data;
        return Some(
            raw.chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
        );
    }
    None
}

/// An upper bound on the elements of a node of constants, from its inputs'
/// sizes (and, for `Expand` and `Range`, the stored values that set the
/// size); `None` when they do not fix it.
fn folded_size(
    op: &str,
    inputs: &[String],
    sizes: &HashMap<&str, u64>,
    stored: &HashMap<&str, &TensorProto>,
) -> Option<u64> {
    let size = |i: usize| inputs.get(i).and_then(|n| sizes.get(n.as_str())).copied();
    let values =
        |i: usize| inputs.get(i).and_then(|n| stored.get(n.as_str())).and_then(|t| int_values(t));
    match op {
        // A shape or a size: as many values as the input has axes, or one.
        "Shape" | "Size" => Some(16),
        // As large as the data, or smaller.
        "Cast" | "Identity" | "Transpose" | "Reshape" | "Flatten" | "Unsqueeze" | "Relu"
        | "Exp" | "Erf" | "Sqrt" | "Softmax" | "ReduceMean" | "ReduceSum" | "Slice" => size(0),
        "Concat" => {
            inputs.iter().try_fold(0u64, |n, i| sizes.get(i.as_str()).map(|s| n.saturating_add(*s)))
        }
        "Expand" => {
            let shape = values(1)?;
            let target = shape
                .iter()
                .try_fold(1u64, |n, &d| u64::try_from(d).ok().map(|d| n.saturating_mul(d)))?;
            Some(target.max(size(0)?))
        }
        "Range" => {
            let (start, limit, delta) = (values(0)?, values(1)?, values(2)?);
            let (start, limit, delta) = (*start.first()?, *limit.first()?, *delta.first()?);
            if delta == 0 {
                return None;
            }
            Some(
                ((limit as i128 - start as i128) / delta as i128).max(0).min(u64::MAX as i128)
                    as u64
                    + 1,
            )
        }
        // Broadcasting and products: at most the product of the inputs' sizes.
        _ => inputs
            .iter()
            .filter(|i| !i.is_empty())
            .try_fold(1u64, |n, i| sizes.get(i.as_str()).map(|s| n.saturating_mul((*s).max(1)))),
    }
}

/// Holds every tensor of a planned part to [`MAX_ELEMENTS`], its symbols
/// (the context's length) taken at `block_size`, the most they reach.
pub(crate) fn check_plan(
    plan: &TypedRunnableModel,
    block_size: usize,
    part: &str,
    file: &str,
) -> Result<()> {
    let model = plan.model();
    let mut at_most = SymbolValues::default();
    for s in model.symbols.all_symbols() {
        at_most = at_most.with(&s, block_size as i64);
    }
    for node in model.nodes() {
        for out in &node.outputs {
            let mut n: u64 = 1;
            for d in out.fact.shape.iter() {
                // A dimension tract cannot evaluate was checked before: no
                // node computes a size from constants alone.
                let Ok(v) = d.eval(&at_most).to_i64() else { continue };
                n = n.saturating_mul(u64::try_from(v).unwrap_or(u64::MAX));
            }
            if n > MAX_ELEMENTS {
                return Err(refuse(
                    file,
                    format!(
                        "the {part}'s node {:?} makes a tensor of shape {:?}: {n} elements at a context of {block_size} tokens, more than the {MAX_ELEMENTS} a model's tensor may hold",
                        node.name, out.fact.shape
                    ),
                ));
            }
        }
    }
    Ok(())
}
