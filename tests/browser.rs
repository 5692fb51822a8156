//! The animated SVG in a real browser: headless Chromium (`/usr/bin/chromium`, or the path in
//! `BNBRL_CHROMIUM`). Screenshots of the animation taken at two times are pixel for pixel the
//! stills (`render --animate --frame K`) of the steps the recording holds at those times, and
//! differ from each other. Where no browser is installed, or the browser hangs (killed after
//! `SCREENSHOT_LIMIT_S`), the test prints that it skipped and passes: it checks the SVG, not
//! the machine's browser. CI runs it on a machine with Chromium (Debian package `chromium`).

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bnbrl(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bnbrl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("BNBRL_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    path.exists().then_some(path)
}

/// How long one screenshot may take (s): about 2 s here, 10 s beside a training run. A
/// browser that has not answered by then hangs (a CI machine's Chromium once hung for the
/// whole CI budget) and is killed with its process group.
const SCREENSHOT_LIMIT_S: u64 = 90;

/// A PNG of `svg` after `at_ms` of (virtual) time, at the SVG's own pixel size; `None` when
/// the browser did not finish within [`SCREENSHOT_LIMIT_S`].
fn screenshot(
    browser: &Path,
    svg: &Path,
    size: (u32, u32),
    at_ms: u64,
    work: &Path,
) -> Option<Vec<u8>> {
    let name = format!("{}_{at_ms}", svg.file_stem().unwrap().to_string_lossy());
    let png = work.join(format!("{name}.png"));
    let profile = work.join(format!("profile_{name}"));
    let log = work.join(format!("{name}.log"));
    let _ = std::fs::remove_file(&png);
    // The browser's output goes to a file, not a pipe: nobody reads a pipe while we wait.
    let log_file = std::fs::File::create(&log).unwrap();
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--run-all-compositor-stages-before-draw",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--window-size={},{}", size.0, size.1))
        .arg(format!("--virtual-time-budget={at_ms}"))
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", svg.display()))
        .stdin(Stdio::null())
        .stdout(log_file.try_clone().unwrap())
        .stderr(log_file)
        .process_group(0)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(SCREENSHOT_LIMIT_S);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = Command::new("kill")
                .args(["-KILL", "--", &format!("-{}", child.id())])
                .status();
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        png.exists(),
        "chromium wrote no screenshot: {}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    Some(std::fs::read(&png).unwrap())
}

/// Copies the screenshots and SVGs of a failed check out of the temporary folder (which is
/// deleted when the test ends) into cargo's per-test scratch folder, and returns where.
fn keep_evidence(work: &Path) -> PathBuf {
    let kept = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser_failure");
    let _ = std::fs::remove_dir_all(&kept);
    std::fs::create_dir_all(&kept).unwrap();
    for entry in std::fs::read_dir(work).unwrap().flatten() {
        let path = entry.path();
        if matches!(
            path.extension().and_then(|e| e.to_str()),
            Some("png" | "svg")
        ) {
            std::fs::copy(&path, kept.join(entry.file_name())).unwrap();
        }
    }
    kept
}

/// The `width` and `height` attributes of the SVG's root element (px).
fn svg_size(svg: &str) -> (u32, u32) {
    let attr = |name: &str| -> u32 {
        let start = svg.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        svg[start..].split('"').next().unwrap().parse().unwrap()
    };
    (attr("width"), attr("height"))
}

#[test]
fn the_animation_shows_each_recorded_step_at_its_time_in_chromium() {
    let Some(browser) = chromium() else {
        eprintln!(
            "SKIPPED: no Chromium at /usr/bin/chromium (apt-get install chromium, or set \
             BNBRL_CHROMIUM); the animated SVG was not checked in a browser"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().canonicalize().unwrap();
    let rec = work.join("rec");
    bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--episodes",
        "1",
        "--quiet",
        "--record",
        rec.to_str().unwrap(),
    ]);
    let episode = rec.join("episode_0000.csv");
    let robot_states = std::fs::read_to_string(&episode)
        .unwrap()
        .lines()
        .filter(|l| l.contains(",robot,"))
        .count();
    assert!(robot_states > 9, "a short episode: {robot_states} states");
    let animated = work.join("animated.svg");
    bnbrl(&[
        "render",
        "--animate",
        episode.to_str().unwrap(),
        "--out",
        animated.to_str().unwrap(),
    ]);
    let size = svg_size(&std::fs::read_to_string(&animated).unwrap());
    let still = |step: u64| {
        let path = work.join(format!("still_{step}.svg"));
        bnbrl(&[
            "render",
            "--animate",
            episode.to_str().unwrap(),
            "--frame",
            &step.to_string(),
            "--out",
            path.to_str().unwrap(),
        ]);
        screenshot(&browser, &path, size, 100, &work)
    };
    // Every screenshot returns None where the browser hung; the checks then stop there.
    let checked = (|| -> Option<()> {
        // Headless Chromium's virtual clock lands within about one step of the time asked for
        // (seen: 2,300 ms showing step 10 and 2,375 ms step 9), so each screenshot must be
        // exactly the still of its step or of a neighbour, and the two must show different
        // steps in order. A browser's first screenshot on a fresh machine can be painted
        // before its fonts are ready (seen once in CI): one warm-up screenshot first, and up
        // to three tries each.
        let dt_ms = 250;
        still(0)?;
        let mut shown_steps = Vec::new();
        let mut stills_of_shown = Vec::new();
        for step in [2u64, 9] {
            let at_ms = step * dt_ms + dt_ms / 2;
            let stills = (step - 1..=step + 1)
                .map(|k| still(k).map(|png| (k, png)))
                .collect::<Option<Vec<(u64, Vec<u8>)>>>()?;
            let mut matching = Vec::new();
            for _ in 0..3 {
                let shown = screenshot(&browser, &animated, size, at_ms, &work)?;
                matching = stills
                    .iter()
                    .filter(|(_, png)| *png == shown)
                    .map(|(k, _)| *k)
                    .collect();
                if !matching.is_empty() {
                    break;
                }
            }
            assert!(
                matching.len() == 1,
                "at {at_ms} ms the animation is not the still of step {step} or a neighbour \
                 (matches: {matching:?}); the screenshots and SVGs are kept in {}",
                keep_evidence(&work).display()
            );
            shown_steps.push(matching[0]);
            stills_of_shown.push(stills.into_iter().find(|(k, _)| *k == step).unwrap().1);
        }
        assert!(
            shown_steps[0] < shown_steps[1],
            "steps shown: {shown_steps:?}"
        );
        assert!(
            stills_of_shown[0] != stills_of_shown[1],
            "steps 2 and 9 look the same"
        );
        Some(())
    })();
    if checked.is_none() {
        eprintln!(
            "SKIPPED: Chromium at {} did not finish a screenshot within {SCREENSHOT_LIMIT_S} s \
             and was killed; the animated SVG was not checked in a browser",
            browser.display()
        );
    }
}
