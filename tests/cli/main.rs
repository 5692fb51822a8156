//! End-to-end tests of the built binary, one module per area: evaluation and its CSVs, figures
//! and recordings, what bad input gets, the predictor's commands, and training. The helpers
//! here run the binary and read what it wrote.

mod errors;
mod eval;
mod figures;
mod predictor;
mod train;

use std::path::Path;
use std::process::{Command, Output};

fn bnbrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs the binary until `ready` exists (a file it writes after its first update, when the
/// Ctrl-C handler is installed), sends SIGINT and waits for it to finish. It waits up to 10
/// minutes for `ready`, so a loaded machine makes the test slower, not wrong.
fn interrupted_once(args: &[&str], ready: &Path) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !ready.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("exited ({status}) before writing {}", ready.display());
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(600),
            "{} did not appear within 10 minutes",
            ready.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    child.wait_with_output().unwrap()
}

/// A predictor config in `dir`: windows at `dir/w.bin`, the model in `dir/model`.
fn predictor_config(dir: &Path, train_episodes: usize, epochs: usize) -> std::path::PathBuf {
    let d = dir.display();
    let config = dir.join("gst.toml");
    std::fs::write(
        &config,
        format!(
            "[predictor.data]\ntrain_episodes = {train_episodes}\nval_episodes = 2\npath = \"{d}/w.bin\"\n\
             [predictor.train]\nepochs = {epochs}\nbatch_size = 16\nout_dir = \"{d}/model\"\n"
        ),
    )
    .unwrap();
    config
}

/// Asserts that the command failed and that its error names every one of `needles`.
fn fails_mentioning(out: &Output, needles: &[&str]) {
    let err = stderr(out);
    assert!(!out.status.success(), "expected a failure; stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "the error does not mention {n:?}: {err}");
    }
}

fn csv_rows(path: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(path)
        .unwrap()
        .records()
        .map(|r| r.unwrap())
        .collect()
}

/// A tiny training config: few humans, a small network, constant-velocity predictions.
fn tiny_train_config(dir: &Path, kind: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let config = dir.join(format!("{kind}.toml"));
    std::fs::write(
        &config,
        format!(
            "[sim]\nhuman_count = 3\n[policy]\nkind = \"{kind}\"\n\
             [policy.net]\nhuman_hidden = 8\nhuman_embed = 8\nheads = 2\nrh_attn_dim = 8\n\
             robot_embed = 8\ngru_dim = 8\nhead_hidden = 8\nedge_dim = 8\nbelief_gru_dim = 8\n\
             [predictor]\nkind = \"const_vel\"\n\
             [train]\nenvs = 4\nrollout = 8\nminibatches = 2\nepochs = 2\nlr = 1e-3\n\
             total_steps = 128\nout_dir = \"{}\"\neval_every = 2\neval_episodes = 4\n",
            dir.join(kind).display()
        ),
    )
    .unwrap();
    config
}
