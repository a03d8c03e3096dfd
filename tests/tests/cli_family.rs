//! The binaries as one family (docs/USAGE.md, "One family"): every command
//! that prints figures prints a table and takes `--json`; `--seed` defaults
//! to 1 where it draws the tasks a figure is measured on and to 0 where it
//! draws one example or a training run. Read from each command's `--help`,
//! so a new command or a changed default has to take a side.

use std::process::Command;

use icrl_tests::fuzz::sibling_binary;

fn help(bin: &str, sub: &[&str]) -> String {
    let out = Command::new(sibling_binary(bin).unwrap()).args(sub).arg("--help").output().unwrap();
    assert!(out.status.success(), "{bin} {sub:?} --help: {out:?}");
    String::from_utf8(out.stdout).unwrap()
}

/// The `--seed` default a help text states, if it has the flag.
fn seed_default(text: &str) -> Option<Option<u64>> {
    let mut lines = text.lines().skip_while(|l| !l.trim_start().starts_with("--seed"));
    let mut item = lines.next()?.to_string();
    // A description wrapped onto more lines, up to the next option.
    for l in lines.take_while(|l| !l.trim_start().starts_with('-') && !l.trim().is_empty()) {
        item.push_str(l);
    }
    Some(item.find("[default: ").map(|i| {
        let v = &item[i + 10..];
        v[..v.find(']').unwrap()].parse().unwrap()
    }))
}

#[test]
fn figure_commands_take_json_and_seeds_follow_one_convention() {
    // (binary, subcommand, prints figures, --seed default: None = no flag, Some(None) = no default)
    let family: [(&str, &[&str], bool, Option<Option<u64>>); 17] = [
        ("icrl-run", &["eval"], true, Some(Some(1))),
        ("icrl-run", &["maml"], true, Some(Some(1))),
        ("icrl-run", &["compare"], true, Some(Some(1))),
        ("icrl-run", &["gallery"], true, Some(Some(1))),
        ("icrl-run", &["check"], true, None),
        ("icrl-run", &["bless"], false, Some(Some(1))),
        ("icrl-run", &["info"], false, None),
        ("icrl-run", &["seal"], false, None),
        ("icrl-run", &["keygen"], false, None),
        ("icrl-run", &["sign"], false, None),
        ("icrl-env", &["stats"], true, None),
        ("icrl-env", &["baselines"], true, Some(Some(1))),
        ("icrl-env", &["demo"], false, Some(Some(0))),
        ("icrl-env", &["render"], false, Some(Some(0))),
        ("icrl-env", &["episodes"], false, Some(Some(0))),
        ("icrl-train", &[], false, Some(None)),
        ("icrl-sweep", &["run"], false, None),
    ];
    for (bin, sub, figures, seed) in family {
        let text = help(bin, sub);
        assert_eq!(text.contains("--json"), figures, "{bin} {sub:?}: --json");
        assert_eq!(seed_default(&text), seed, "{bin} {sub:?}: --seed");
    }
    // Every subcommand of the two CLIs with subcommands is in the family above.
    for (bin, listed) in [("icrl-run", 10), ("icrl-env", 5)] {
        let text = help(bin, &[]);
        let commands = text
            .split("Commands:")
            .nth(1)
            .unwrap()
            .split("\n\n")
            .next()
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("  ") && !l.trim_start().starts_with("help"))
            .filter(|l| l.len() > 2 && !l[2..].starts_with(' '))
            .count();
        assert_eq!(commands, listed, "{bin}: a new subcommand must join the family test");
    }
}
