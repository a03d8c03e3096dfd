//! A resource bomb in a re-sealed (or unsealed) model file is refused before
//! it allocates: the graph is held to the contract (outputs, operators,
//! stored tensors, nothing folded from constants) and its planned shapes are
//! bounded at the block size.

use std::path::Path;

use icrl_runtime::{IcrlPolicy, SealRule};
use prost::Message;
use tract_onnx::pb::{tensor_proto, ModelProto, NodeProto, TensorProto, ValueInfoProto};

fn shipped_graph() -> ModelProto {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx");
    let bytes = std::fs::read(path).unwrap();
    let body = icrl_model_file::integrity::unsealed_body(&bytes).unwrap();
    ModelProto::decode(body).unwrap()
}

fn load(model: &ModelProto) -> Result<IcrlPolicy, String> {
    IcrlPolicy::from_bytes_with(&model.encode_to_vec(), "bomb.onnx", SealRule::Optional)
        .map_err(|e| e.to_string())
}

fn refused(model: &ModelProto, wanted: &str) {
    match load(model) {
        Ok(_) => panic!("loaded a graph that should be refused ({wanted})"),
        Err(e) => assert!(e.contains(wanted) && e.contains("bomb.onnx"), "{e}"),
    }
}

fn int64s(name: &str, dims: &[i64], values: &[i64]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: tensor_proto::DataType::Int64 as i32,
        int64_data: values.to_vec(),
        ..Default::default()
    }
}

fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        op_type: op.into(),
        name: output.into(),
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        ..Default::default()
    }
}

#[test]
fn the_shipped_graph_is_within_the_contract() {
    load(&shipped_graph()).unwrap();
}

#[test]
fn an_extra_output_is_refused() {
    // The reported bomb: an output computed from ConstantOfShape [20000, 20000].
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("bomb_shape", &[2], &[20000, 20000]));
    g.node.push(node("ConstantOfShape", &["bomb_shape"], "bomb"));
    g.output.push(ValueInfoProto { name: "bomb".into(), ..Default::default() });
    refused(&m, "an output \"bomb\" that the contract does not name");
}

#[test]
fn an_operator_the_exporter_never_writes_is_refused() {
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("bomb_shape", &[2], &[20000, 20000]));
    g.node.insert(0, node("ConstantOfShape", &["bomb_shape"], "bomb"));
    refused(&m, "is a ConstantOfShape, an operator the exporter never writes");
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    let mut custom = node("Relu", &["image"], "custom");
    custom.domain = "com.example".into();
    g.node.insert(0, custom);
    refused(&m, "(domain \"com.example\")");
}

#[test]
fn a_graph_that_computes_no_action_is_an_error_not_a_panic() {
    // Found by the fuzz harness (a re-sealed mutant): within the contract's
    // operators, `actions` sliced to no rows (or to fewer values than three a
    // token); the session indexed the first action and panicked.
    for end in [0i64, 1] {
        let mut m = shipped_graph();
        let g = m.graph.as_mut().unwrap();
        let producer = g.node.iter_mut().find(|n| n.output.iter().any(|o| o == "actions")).unwrap();
        for o in producer.output.iter_mut().filter(|o| *o == "actions") {
            *o = "actions_full".into();
        }
        g.initializer.push(int64s("cut_start", &[1], &[0]));
        g.initializer.push(int64s("cut_end", &[1], &[end]));
        g.initializer.push(int64s("cut_axis", &[1], &[if end == 0 { 1 } else { 2 }]));
        g.node.push(node(
            "Slice",
            &["actions_full", "cut_start", "cut_end", "cut_axis"],
            "actions",
        ));
        // Refused at load (the runtime's own decoder is held to tract's
        // actions on a probe there), or, with tract decoding, at the first
        // token read.
        let policy = match load(&m) {
            Err(e) => {
                assert!(e.contains("action values for") && e.contains("bomb.onnx"), "{e}");
                continue;
            }
            Ok(p) => p,
        };
        let demo = icrl_env::DemoFile::parse(
            &std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/demo.json"),
            )
            .unwrap(),
            "demo",
        )
        .unwrap();
        let e = match icrl_runtime::run_demo(&policy, &demo) {
            Ok(_) => panic!("a graph that computes no action was rolled out"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("action values for") && e.contains("bomb.onnx"), "{e}");
    }
}

#[test]
fn a_maml_file_is_held_to_its_contract_too() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/maml-tiny-synthetic/model.onnx");
    let bytes = std::fs::read(path).unwrap();
    let body = icrl_model_file::integrity::unsealed_body(&bytes).unwrap();
    let shipped = ModelProto::decode(body).unwrap();
    let load = |m: &ModelProto| {
        icrl_runtime::MamlPolicy::from_bytes_with(
            &m.encode_to_vec(),
            "bomb.onnx",
            SealRule::Optional,
        )
        .map(|_| ())
        .map_err(|e| e.to_string())
    };
    load(&shipped).unwrap();
    // The reported bomb, in the MAML graph: an extra output of ConstantOfShape.
    let mut m = shipped.clone();
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("bomb_shape", &[2], &[20000, 20000]));
    g.node.push(node("ConstantOfShape", &["bomb_shape"], "bomb"));
    g.output.push(ValueInfoProto { name: "bomb".into(), ..Default::default() });
    let e = load(&m).unwrap_err();
    assert!(e.contains("an output \"bomb\" that the contract does not name"), "{e}");
    // An Expand of a constant to 400 million elements, folded at load.
    let mut m = shipped;
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("one", &[1], &[1]));
    g.initializer.push(int64s("huge", &[2], &[20000, 20000]));
    g.node.insert(0, node("Expand", &["one", "huge"], "folded"));
    let e = load(&m).unwrap_err();
    assert!(e.contains("folded"), "{e}");
}

#[test]
fn sealing_a_graph_outside_the_contract_names_the_node_not_another_kind() {
    // `icrl-run seal` tries an ICRL file, then a MAML one: an ICRL file
    // refused for its graph (what a careless PyTorch export gives) is told
    // why, not that it is "not a MAML policy".
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("bomb_shape", &[2], &[2, 2]));
    g.node.insert(0, node("ConstantOfShape", &["bomb_shape"], "bomb"));
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("model.onnx");
    std::fs::write(&file, m.encode_to_vec()).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .args(["seal", "--without-data-set"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is a ConstantOfShape") && !err.contains("MAML"), "{err}");
}

#[test]
fn a_tensor_folded_from_constants_is_refused() {
    // Expand of a small stored tensor to [20000, 20000]: folded at load.
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    g.initializer.push(int64s("one", &[1], &[1]));
    g.initializer.push(int64s("bomb_shape", &[2], &[20000, 20000]));
    g.node.insert(0, node("Expand", &["one", "bomb_shape"], "bomb"));
    refused(
        &m,
        "node \"bomb\" (Expand) computes from constants alone a tensor of up to 400000000 elements",
    );
}

#[test]
fn a_stored_tensor_over_the_bound_is_refused_from_its_dimensions() {
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    // Only the dimensions are given: the bound is checked before any data is read.
    g.initializer.push(int64s("huge", &[20000, 20000], &[]));
    refused(&m, "the initializer \"huge\" has dimensions [20000, 20000] (400000000 elements)");
    let mut m = shipped_graph();
    m.graph.as_mut().unwrap().initializer.push(int64s("negative", &[-1, 4], &[]));
    refused(&m, "(overflowing)");
}

#[test]
fn a_context_length_stretched_past_the_bound_is_refused_after_planning() {
    // The causal mask's key range made a billion longer: an input-dependent
    // size, so it is the planned shapes at the block size that catch it.
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    let at = g.node.iter().rposition(|n| n.op_type == "Range").expect("the mask's Range");
    let limit = g.node[at].input[1].clone();
    g.initializer.push(int64s("billion", &[], &[1_000_000_000]));
    g.node.insert(at, node("Add", &[&limit, "billion"], "stretched"));
    g.node[at + 1].input[1] = "stretched".into();
    refused(&m, "at a context of 104 tokens");
}

#[test]
fn a_stored_tensor_must_hold_the_elements_it_declares() {
    // Found by the fuzz harness (seed 1, case 280,069): an initializer that
    // declares one float and stores none, wired into a node, made tract's
    // optimiser read its first element unchecked: a segfault, no error.
    let float = |name: &str, dims: &[i64], raw: Vec<u8>, floats: Vec<f32>| TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: tensor_proto::DataType::Float as i32,
        raw_data: raw,
        float_data: floats,
        ..Default::default()
    };
    let with = |t: TensorProto| {
        let mut m = shipped_graph();
        let g = m.graph.as_mut().unwrap();
        // On the path: the first Mul's second input becomes the tensor.
        let mul = g.node.iter_mut().find(|n| n.op_type == "Mul").expect("the graph has a Mul");
        mul.input[1] = t.name.clone();
        g.initializer.push(t);
        m
    };
    refused(
        &with(float("empty", &[1], vec![], vec![])),
        "declares dimensions [1] (1 elements) but its data holds 0",
    );
    refused(&with(float("cut", &[2], vec![0; 4], vec![])), "its data holds 1");
    refused(&with(float("ragged", &[1], vec![0; 3], vec![])), "no whole number of them");
    refused(&with(float("short", &[3], vec![], vec![1.0])), "its data holds 1");
    // A scalar stores one element; the same tensor with its data is no refusal of the contract's.
    match load(&with(float("whole", &[], 1f32.to_le_bytes().to_vec(), vec![]))) {
        Ok(_) => {}
        Err(e) => assert!(!e.contains("declares dimensions"), "{e}"),
    }
}

#[test]
fn an_empty_constant_operand_is_refused_before_the_optimiser_reads_it() {
    // The same fuzz case's mechanism, built by hand: the exact GELU's
    // `1 + erf(..)` with its constant 1 replaced by a tensor of no element.
    // tract's GELU rule reads that constant as a scalar unchecked; before
    // the check the process died here with a segfault.
    let mut m = shipped_graph();
    let g = m.graph.as_mut().unwrap();
    let erf = g.node.iter().find(|n| n.op_type == "Erf").expect("the graph's exact GELU").output[0]
        .clone();
    let add = g
        .node
        .iter_mut()
        .find(|n| n.op_type == "Add" && n.input.contains(&erf))
        .expect("the GELU's 1 + erf");
    let slot = add.input.iter().position(|i| *i != erf).unwrap();
    add.input[slot] = "empty_one".into();
    g.initializer.push(TensorProto {
        name: "empty_one".into(),
        dims: vec![0],
        data_type: tensor_proto::DataType::Float as i32,
        ..Default::default()
    });
    refused(&m, "has a constant operand with no element");
}
