//! `watch --metrics`: the live figures as OpenMetrics text and the live
//! page, scraped during a simulated acquisition, checked against the
//! run's own report at the end; and the errors of a bad use.

mod common;
use common::{BIN, lumenmesh, p, stderr};

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::time::Duration;

/// A free loopback port (bound, then released).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `GET path` on 127.0.0.1:port: the body, if the server answered 200
/// (a request met by the server's shutdown at the run's end is not).
fn get(port: u16, path: &str) -> Option<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: localhost\r\n\r\n").ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    let (head, body) = text.split_once("\r\n\r\n")?;
    let ok = head.starts_with("HTTP/1.") && head.split(' ').nth(1) == Some("200");
    ok.then(|| body.to_string())
}

/// The value of the sample `name` (no labels) in OpenMetrics text.
fn sample(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(name).and_then(|r| r.strip_prefix(' ')))
        .and_then(|v| v.trim().parse().ok())
}

#[test]
fn metrics_and_the_live_page_follow_the_acquisition() {
    let dir = tempfile::tempdir().unwrap();
    let (src, live, out) = (
        dir.path().join("src"),
        dir.path().join("live"),
        dir.path().join("out"),
    );
    let o = lumenmesh(&[
        "phantom",
        "urethra",
        "--out",
        p(&src),
        "--width",
        "64",
        "--height",
        "64",
        "--slices",
        "60",
        "--spacing",
        "0.7,0.7,1.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let port = free_port();
    let mut watch = Command::new(BIN)
        .args([
            "watch",
            p(&live),
            "--out",
            p(&out),
            "--metrics",
            &port.to_string(),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut sim = Command::new(BIN)
        .args([
            "simulate",
            "--from",
            p(&src),
            "--to",
            p(&live),
            "--rate",
            "40",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // scrape every 100 ms while the run lasts
    let (mut scrapes, mut last, mut page, mut status) = (0, None, None, None);
    while watch.try_wait().unwrap().is_none() {
        if let Some(text) =
            get(port, "/metrics").filter(|t| t.contains("lumenmesh_slices_in_total"))
        {
            scrapes += 1;
            last = Some(text);
            page = page.or_else(|| get(port, "/"));
            status = get(port, "/status.json").or(status);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    sim.wait().unwrap();
    assert!(watch.wait().unwrap().success());
    assert!(scrapes >= 3, "only {scrapes} scrapes during the run");
    let text = last.expect("a scrape");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let slices = report["slices"].as_f64().unwrap();
    let rings = report["rings"].as_array().unwrap().len() as f64;
    let slices_in = sample(&text, "lumenmesh_slices_in_total").unwrap();
    let rings_out = sample(&text, "lumenmesh_rings_out_total").unwrap();
    assert!(
        slices_in > 0.0 && slices_in <= slices,
        "{slices_in} of {slices}"
    );
    assert!(
        rings_out > 0.0 && rings_out <= rings,
        "{rings_out} of {rings}"
    );
    // the histogram: cumulative buckets, +Inf = count, no more slices than arrived
    let count = sample(&text, "lumenmesh_slice_latency_ms_count").unwrap();
    let buckets: Vec<f64> = text
        .lines()
        .filter(|l| l.starts_with("lumenmesh_slice_latency_ms_bucket"))
        .map(|l| l.rsplit(' ').next().unwrap().parse().unwrap())
        .collect();
    assert!(buckets.windows(2).all(|w| w[0] <= w[1]), "{buckets:?}");
    assert_eq!(*buckets.last().unwrap(), count);
    assert!(count > 0.0 && count <= slices_in);
    assert!(text.contains("# TYPE lumenmesh_slice_latency_ms histogram"));
    // the stages' busy time grows with the work done
    for stage in ["smoothing", "tracking", "sink"] {
        let ms = sample(&text, &format!("lumenmesh_{stage}_busy_ms_total")).unwrap();
        assert!(ms > 0.0, "{stage} busy {ms} ms");
    }
    // the page is self-contained: nothing fetched from outside the machine
    let page = page.expect("the live page");
    assert!(page.contains("<svg") && page.contains("/status.json"));
    assert!(!page.contains("src=\"http") && !page.contains("href=\"http"));
    let status: serde_json::Value = serde_json::from_str(&status.expect("status")).unwrap();
    let series = status["latency_ms"].as_array().unwrap();
    assert!(!series.is_empty() && series.len() as f64 <= slices_in);
}

#[test]
fn metrics_is_refused_for_batch_and_for_a_bad_address() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    let o = lumenmesh(&["phantom", "straight", "--out", p(&src), "--slices", "20"]);
    assert!(o.status.success());
    let o = lumenmesh(&[
        "mesh",
        p(&src),
        "--out",
        p(&dir.path().join("o")),
        "--metrics",
        "0",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("--metrics"),
        "{}",
        stderr(&o)
    );
    let o = lumenmesh(&[
        "watch",
        p(&src),
        "--out",
        p(&dir.path().join("o2")),
        "--metrics",
        "127.0.0.1:99999",
    ]);
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains("127.0.0.1:99999"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
