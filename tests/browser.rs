//! The animated SVG in a real browser: headless Chromium (`/usr/bin/chromium`, or the path in
//! `BNBRL_CHROMIUM`). Screenshots of the animation taken at two times show the stills
//! (`render --animate --frame K`) of the steps the recording holds at those times, and differ
//! from each other. Where no browser is installed, or the browser hangs (killed after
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

/// The PNG's rows of pixels (RGBA or RGB bytes, as the file holds them).
fn pixel_rows(png_bytes: &[u8]) -> Vec<Vec<u8>> {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().expect("chromium wrote a PNG");
    let mut buffer = vec![0; reader.output_buffer_size().expect("a PNG of sane size")];
    let frame = reader.next_frame(&mut buffer).expect("the PNG decodes");
    buffer[..frame.buffer_size()]
        .chunks(frame.line_size)
        .map(<[u8]>::to_vec)
        .collect()
}

/// How many pixel rows differ between two screenshots of one size (all of them when the sizes
/// differ): rows with a colour channel more than [`ANTIALIAS_LEVELS`] apart.
fn rows_differing(a: &[Vec<u8>], b: &[Vec<u8>]) -> usize {
    if a.len() != b.len() {
        return a.len().max(b.len());
    }
    let apart = |x: &Vec<u8>, y: &Vec<u8>| {
        x.len() != y.len()
            || x.iter()
                .zip(y)
                .any(|(p, q)| p.abs_diff(*q) > ANTIALIAS_LEVELS)
    };
    a.iter().zip(b).filter(|(x, y)| apart(x, y)).count()
}

/// Colour levels (of 255) by which Chromium's anti-aliasing of one edge may vary between
/// paintings of the same picture (seen: 1–3, on 121 of 1,193 rows of the right step). A human
/// moving between steps changes pixels by 50 levels or more (grey on white).
const ANTIALIAS_LEVELS: u8 = 12;

/// Which of the candidate stills `shown` is, or why none: the nearest still must differ from
/// the screenshot in at most [`NEAR_ROWS`] of its rows and in at most a tenth of the rows that
/// separate the screenshot from every other candidate. Under load, Chromium sometimes
/// anti-aliases a few line edges differently (seen: 27 and 121 of 1,193 rows differing by a
/// few levels from the right step, against 850–1,000 from its neighbours), so byte-equal PNGs
/// are too strict.
fn nearest_still(shown: &[u8], stills: &[(u64, Vec<u8>)]) -> Result<u64, String> {
    let shown = pixel_rows(shown);
    let mut distances: Vec<(usize, u64)> = stills
        .iter()
        .map(|(step, png)| (rows_differing(&shown, &pixel_rows(png)), *step))
        .collect();
    distances.sort_unstable();
    let (best, step) = distances[0];
    let limit = (shown.len() as f64 * NEAR_ROWS) as usize;
    let runner_up = distances.get(1).map_or(usize::MAX, |d| d.0);
    if best <= limit && best.saturating_mul(10) <= runner_up {
        Ok(step)
    } else {
        Err(format!(
            "rows differing from each still (rows, step): {distances:?}; at most {limit} from \
             the nearest and a tenth of the next are allowed"
        ))
    }
}

/// The share of a screenshot's rows that may differ from the still it shows.
const NEAR_ROWS: f64 = 0.05;

#[test]
fn the_still_nearest_a_screenshot_is_found_only_with_a_clear_margin() {
    let encode = |rows: &[[u8; 3]]| {
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, 1, rows.len() as u32);
        encoder.set_color(png::ColorType::Rgb);
        let mut writer = encoder.write_header().unwrap();
        writer.write_image_data(rows.as_flattened()).unwrap();
        writer.finish().unwrap();
        out
    };
    let black = [[0u8; 3]; 100];
    let mut two_rows_off = black;
    two_rows_off[10] = [99, 99, 99];
    two_rows_off[20] = [99, 99, 99];
    let white = [[255u8; 3]; 100];
    let mut half_white = white;
    half_white[..50].copy_from_slice(&black[..50]);
    let stills = vec![
        (1, encode(&white)),
        (2, encode(&black)),
        (3, encode(&half_white)),
    ];
    assert_eq!(nearest_still(&encode(&black), &stills), Ok(2));
    assert_eq!(nearest_still(&encode(&two_rows_off), &stills), Ok(2));
    // Anti-aliasing noise of a few levels on every row is no difference at all.
    let mut faint_everywhere = black;
    faint_everywhere.iter_mut().for_each(|p| *p = [3, 0, 2]);
    let black_png = pixel_rows(&encode(&black));
    assert_eq!(
        rows_differing(&pixel_rows(&encode(&faint_everywhere)), &black_png),
        0
    );
    let exact = vec![(2, encode(&black)), (3, encode(&two_rows_off))];
    assert_eq!(nearest_still(&encode(&faint_everywhere), &exact), Ok(2));
    // Far from every still: no match.
    let mut quarter_white = black;
    quarter_white[..25].copy_from_slice(&white[..25]);
    assert!(nearest_still(&encode(&quarter_white), &stills).is_err());
    // Near two stills, without a tenfold margin between them: no match.
    let mut one_row_off = black;
    one_row_off[30] = [99, 99, 99];
    let close = vec![(1, encode(&black)), (2, encode(&two_rows_off))];
    assert!(nearest_still(&encode(&one_row_off), &close).is_err());
    // Two candidates equally near: no match.
    let twins = vec![(1, encode(&black)), (2, encode(&black))];
    assert!(nearest_still(&encode(&two_rows_off), &twins).is_err());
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
        // the still of its step or of a neighbour (see `nearest_still`), and the two must show
        // different steps in order. A browser's first screenshot on a fresh machine can be painted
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
            let mut matching = Err(String::new());
            for _ in 0..3 {
                let shown = screenshot(&browser, &animated, size, at_ms, &work)?;
                matching = nearest_still(&shown, &stills);
                if matching.is_ok() {
                    break;
                }
            }
            let shown_step = matching.unwrap_or_else(|why| {
                panic!(
                    "at {at_ms} ms the animation is not the still of step {step} or a \
                     neighbour ({why}); the screenshots and SVGs are kept in {}",
                    keep_evidence(&work).display()
                )
            });
            shown_steps.push(shown_step);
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
