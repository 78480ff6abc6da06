//! The systemd unit, checked by the real systemd tools: `systemd-analyze verify` and
//! `systemd-analyze security` (exposure ≤ 2.0).

use std::process::Command;

fn unit_with_built_binary(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/superpose.service"
    ))
    .unwrap();
    // verify checks that ExecStart's program exists: point it at the binary just built.
    let text = text.replace("/usr/bin/superpose", env!("CARGO_BIN_EXE_superpose"));
    let path = dir.join("superpose.service");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn unit_verifies_and_is_hardened() {
    let tmp = tempfile::tempdir().unwrap();
    let unit = unit_with_built_binary(tmp.path());
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .expect("systemd-analyze (Debian package systemd) is installed by scripts/setup.sh");
    assert!(
        out.status.success(),
        "verify: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "verify warnings: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true"])
        .arg(&unit)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .expect("an exposure line");
    let value: f64 = line
        .split(':')
        .nth(1)
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("a number");
    eprintln!("systemd-analyze security: exposure {value}");
    assert!(value <= 2.0, "exposure {value}: {line}");
}
