//! `icrl-run keygen`, `sign` and `--trusted-key`: only models signed by the
//! trusted key load, through every path (a model file, the built-in model,
//! the gate).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn icrl_run(args: &[&str], env_key: Option<&Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_icrl-run"));
    c.args(args).env_remove("ICRL_TRUSTED_KEY");
    if let Some(k) = env_key {
        c.env("ICRL_TRUSTED_KEY", k);
    }
    c.output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic")
}

#[test]
fn only_models_signed_by_the_trusted_key_load() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).display().to_string();
    // Two key pairs; a second keygen into the same name is refused.
    for name in ["alice", "mallory"] {
        let o = icrl_run(&["keygen", "--out", &d(name)], None);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let again = icrl_run(&["keygen", "--out", &d("alice")], None);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("--force"));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(d("alice.key")).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600, "the secret key is its owner's only");
    }
    // A copy of the shipped model folder, its model signed by alice.
    let folder = dir.path().join("tiny-synthetic");
    std::fs::create_dir(&folder).unwrap();
    for entry in std::fs::read_dir(shipped_dir()).unwrap() {
        let entry = entry.unwrap();
        let to = folder.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            std::fs::create_dir(&to).unwrap();
            for f in std::fs::read_dir(entry.path()).unwrap() {
                let f = f.unwrap();
                std::fs::copy(f.path(), to.join(f.file_name())).unwrap();
            }
        } else {
            std::fs::copy(entry.path(), &to).unwrap();
        }
    }
    let model = folder.join("model.onnx").display().to_string();
    let info = |key: &str| icrl_run(&["info", &model, "--trusted-key", key], None);
    let unsigned = info(&d("alice.pub"));
    assert_eq!(unsigned.status.code(), Some(2));
    assert!(stderr(&unsigned).contains("carries no signature"), "{}", stderr(&unsigned));
    let o = icrl_run(&["sign", "--key", &d("alice.key"), &model], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(Path::new(&format!("{model}.sig")).exists());
    let resign = icrl_run(&["sign", "--key", &d("alice.key"), &model], None);
    assert_eq!(resign.status.code(), Some(2), "an existing signature is kept without --force");
    // Alice's key accepts it (as a flag and through ICRL_TRUSTED_KEY); Mallory's does not.
    assert!(info(&d("alice.pub")).status.success(), "{}", stderr(&info(&d("alice.pub"))));
    let via_env = icrl_run(&["info", &model], Some(&dir.path().join("alice.pub")));
    assert!(via_env.status.success(), "{}", stderr(&via_env));
    let other = info(&d("mallory.pub"));
    assert_eq!(other.status.code(), Some(2));
    assert!(stderr(&other).contains("not by the trusted key"), "{}", stderr(&other));
    // The gate checks the signature before anything runs.
    let gate =
        icrl_run(&["check", folder.to_str().unwrap(), "--trusted-key", &d("mallory.pub")], None);
    assert_eq!(gate.status.code(), Some(2), "{}", stderr(&gate));
    // Without a key nothing is asked; with one, the built-in models are refused.
    assert!(icrl_run(&["info", &model], None).status.success());
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/demo.json");
    let built_in =
        icrl_run(&["--demo", demo.to_str().unwrap(), "--trusted-key", &d("alice.pub")], None);
    assert_eq!(built_in.status.code(), Some(2));
    assert!(stderr(&built_in).contains("built into the binary"), "{}", stderr(&built_in));
    // One byte of the model changed after signing: refused by the signature.
    let mut bytes = std::fs::read(&model).unwrap();
    let last = bytes.len() - 1;
    bytes[last / 2] ^= 1;
    std::fs::write(&model, &bytes).unwrap();
    let altered = info(&d("alice.pub"));
    assert_eq!(altered.status.code(), Some(2));
    assert!(stderr(&altered).contains("are not those signed"), "{}", stderr(&altered));
    // A key file that is not a key.
    let bad = icrl_run(&["info", &model, "--trusted-key", &model], None);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
}
