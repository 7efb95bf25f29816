//! Data I/O of the `kfsc` binary (issue 16): `.npy` wherever CSV is read or written, `-` for
//! standard input and output, and the errors of bad `.npy` files.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

/// `kfsc args` with `input` on its standard input.
fn kfsc_stdin(args: &[&str], input: &[u8]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_kfsc"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run kfsc");
    child.stdin.take().expect("stdin").write_all(input).expect("write stdin");
    child.wait_with_output().expect("wait for kfsc")
}

fn paper_toml() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml").display().to_string()
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[track_caller]
fn ok(out: &Output) -> Vec<u8> {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    out.stdout.clone()
}

#[track_caller]
fn fails(out: &Output, code: i32, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr should mention {n:?}: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// The values of a CSV text, row by row.
fn csv_values(text: &str) -> Vec<f64> {
    text.lines().flat_map(|l| l.split(',').map(|f| f.parse::<f64>().unwrap()).collect::<Vec<_>>()).collect()
}

/// `(shape text, values)` of an `.npy` file written by kfsc: version 1.0, `<f8`, C order,
/// the header ending at a multiple of 64 bytes (numpy's format).
fn npy_values(bytes: &[u8]) -> (String, Vec<f64>) {
    assert!(bytes.starts_with(b"\x93NUMPY\x01\x00"));
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    assert_eq!((10 + len) % 64, 0);
    let header = std::str::from_utf8(&bytes[10..10 + len]).unwrap();
    assert!(header.starts_with("{'descr': '<f8', 'fortran_order': False, 'shape': (") && header.ends_with('\n'));
    let shape = header[header.find("'shape': ").unwrap() + 9..header.find(')').unwrap() + 1].to_string();
    let values = bytes[10 + len..].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    (shape, values)
}

#[test]
fn npy_and_csv_give_the_same_data_and_the_same_model() {
    let d = scratch("io-npy");
    let (csv, npy) = (d.join("y.csv"), d.join("y.npy"));
    let (csv, npy) = (csv.to_str().unwrap(), npy.to_str().unwrap());
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "3000", "--seed", "5", "-o", csv]));
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "3000", "--seed", "5", "-o", npy]));
    let text = std::fs::read_to_string(csv).unwrap();
    let (shape, values) = npy_values(&std::fs::read(npy).unwrap());
    assert_eq!(shape, "(3000, 1)");
    let from_csv = csv_values(&text);
    assert_eq!(
        values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        from_csv.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    let id = |data: &str| ok(&kfsc(&["identify", data, "--order", "3"]));
    let model = id(csv);
    assert_eq!(model, id(npy));
    // Standard input, as CSV text or as .npy bytes (recognised by the magic).
    assert_eq!(ok(&kfsc_stdin(&["identify", "-", "--order", "3"], text.as_bytes())), model);
    assert_eq!(ok(&kfsc_stdin(&["identify", "-", "--order", "3"], &std::fs::read(npy).unwrap())), model);
    // `-o -` is standard output, like no -o.
    assert_eq!(ok(&kfsc(&["identify", csv, "--order", "3", "-o", "-"])), model);
    let simulated = ok(&kfsc(&["simulate", &paper_toml(), "--samples", "3000", "--seed", "5", "-o", "-"]));
    assert_eq!(simulated, text.as_bytes());
    // `kfsc run --data -` reads standard input too (it looked for a file named `-`), and its
    // report is the file's.
    let report = |dir: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join(dir).join("report.json")).unwrap()).unwrap()
    };
    let (from_file, from_stdin) = (d.join("run-file"), d.join("run-stdin"));
    ok(&kfsc(&["run", "--data", csv, "--order", "3", "-o", from_file.to_str().unwrap()]));
    ok(&kfsc_stdin(&["run", "--data", "-", "--order", "3", "-o", from_stdin.to_str().unwrap()], text.as_bytes()));
    let (a, b) = (report("run-file"), report("run-stdin"));
    assert_eq!((&a["ce"], &a["robust"], &a["trace_R_hat"]), (&b["ce"], &b["robust"], &b["trace_R_hat"]));
    assert_eq!(b["data"], "-");
}

#[test]
fn filter_reads_and_writes_npy() {
    let d = scratch("io-filter");
    let path = |n: &str| d.join(n).display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "2000", "--seed", "9", "-o", &path("y.npy")]));
    ok(&kfsc(&["identify", &path("y.npy"), "--order", "3", "-o", &path("m.json")]));
    ok(&kfsc(&["design", &path("m.json"), "-o", &path("f.json")]));
    ok(&kfsc(&["filter", &path("f.json"), &path("y.npy"), "-o", &path("p.npy")]));
    let csv = String::from_utf8(ok(&kfsc(&["filter", &path("f.json"), &path("y.npy")]))).unwrap();
    let (shape, values) = npy_values(&std::fs::read(path("p.npy")).unwrap());
    assert_eq!(shape, "(2000, 1)");
    assert_eq!(values, csv_values(&csv));
}

#[test]
fn bad_npy_files_are_input_errors_naming_the_file() {
    let d = scratch("io-bad");
    let write = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p.display().to_string()
    };
    let header = |dict: &str| {
        let mut h = format!("{dict}\n").into_bytes();
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.append(&mut h);
        out
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("text.npy", b"1.0\n2.0\n".to_vec(), "no .npy magic"),
        (
            "short.npy",
            header("{'descr': '<f8', 'fortran_order': False, 'shape': (4,), }"),
            "needs 32 data bytes, the file has 0",
        ),
        ("complex.npy", header("{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }"), "is not float64"),
        (
            "cube.npy",
            [header("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 1, 1), }"), vec![0; 8]].concat(),
            "3-D",
        ),
        ("noshape.npy", header("{'descr': '<f8', 'fortran_order': False}"), "no `shape`"),
    ];
    for (name, bytes, needle) in cases {
        let p = write(name, &bytes);
        fails(&kfsc(&["identify", &p, "--order", "1"]), 2, &[name, needle]);
    }
    // NaN is a missing value for identification (issue 15); an infinity stays an error.
    let mut inf = header("{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }");
    for v in [1.0, f64::INFINITY, 2.0] {
        inf.extend_from_slice(&f64::to_le_bytes(v));
    }
    fails(&kfsc(&["identify", &write("inf.npy", &inf), "--order", "1"]), 2, &["inf.npy", "row 2", "not finite"]);
    let mut nan = header("{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }");
    for v in [1.0, f64::NAN, 2.0] {
        nan.extend_from_slice(&f64::to_le_bytes(v));
    }
    fails(&kfsc(&["identify", &write("nan.npy", &nan), "--order", "1"]), 2, &["nan.npy", "too few complete windows"]);
    fails(&kfsc_stdin(&["identify", "-", "--order", "1"], b"1\nabc\n"), 2, &["stdin", "line 2", "abc"]);
    fails(&kfsc_stdin(&["identify", "-", "--order", "1"], b"\xff\xfe"), 2, &["stdin", "UTF-8"]);
}

#[test]
fn every_writing_verb_takes_o_output_and_run_keeps_out() {
    let d = scratch("io-output-flags");
    let dir = |n: &str| d.join(n).display().to_string();
    let base = ["run", &paper_toml(), "--samples", "300,400", "--trials", "2", "--threads", "1"];
    for (flag, name) in [("-o", "short"), ("--output", "long"), ("--out", "alias")] {
        let mut args = base.to_vec();
        let out = dir(name);
        args.extend([flag, out.as_str()]);
        ok(&kfsc(&args));
        assert!(d.join(name).join("summary.csv").exists(), "{flag}");
    }
    assert_eq!(
        std::fs::read(d.join("short/summary.csv")).unwrap(),
        std::fs::read(d.join("alias/summary.csv")).unwrap()
    );
    ok(&kfsc(&["plot", &dir("short"), "-o", &dir("figures")]));
    assert!(d.join("figures/fig2.svg").exists() && d.join("figures/fig3.svg").exists());
    for flag in ["-o", "--out"] {
        let mut shards = Vec::new();
        for i in 0..2 {
            let shard = dir(&format!("shard{i}{flag}"));
            let spec = format!("{i}/2");
            let mut args = base.to_vec();
            args.extend(["--shard", spec.as_str(), "-o", shard.as_str()]);
            ok(&kfsc(&args));
            shards.push(shard);
        }
        let merged = dir(&format!("merged{flag}"));
        ok(&kfsc(&["merge", &shards[0], &shards[1], flag, &merged]));
        assert_eq!(
            std::fs::read(d.join(format!("merged{flag}/summary.csv"))).unwrap(),
            std::fs::read(d.join("short/summary.csv")).unwrap()
        );
    }
    let bounds = dir("bounds.json");
    ok(&kfsc(&["bounds", &paper_toml(), "-o", &bounds]));
    assert!(std::fs::read_to_string(&bounds).unwrap().contains("\"constants\""));
}
