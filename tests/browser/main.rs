//! Browser tests of the wasm API (run in headless Chromium by tests/run.sh):
//!
//! ```text
//! python3 tests/browser/serve.py 8089 . &       # the bundle and the native fixture, with CORS
//! cargo test -p salad --test browser_reference  # target/browser-fixture/reference.json
//! WASM_BINDGEN_TEST_WEBDRIVER_JSON=tests/browser/webdriver.json \
//! CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner CHROMEDRIVER=$(command -v chromedriver) \
//!   cargo test -p salad --target wasm32-unknown-unknown --no-default-features --test browser
//! ```
//!
//! `SALAD_EXPECT_WEBGPU=1` at build time makes the WebGPU parity test fail
//! (instead of skip) when the browser gives no adapter.

#![cfg(target_arch = "wasm32")]

use js_sys::{Array, Float32Array, Function, Object, Reflect, Uint8Array, JSON};
use salad::wasm::generator::Generator;
use salad::wasm::motion_js::{motion_from_bvh, to_bvh, to_json, to_npy};
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;
use wasm_bindgen_test::*;

// In a dedicated worker, as the page runs the model: a long synchronous step
// (loading 45 MB of weights, a CPU denoising step) never blocks the page the
// test runner polls.
wasm_bindgen_test_configure!(run_in_dedicated_worker);

const BASE: &str = match option_env!("SALAD_TEST_SERVER") {
    Some(s) => s,
    None => "http://127.0.0.1:8089/",
};

fn js(s: &str) -> JsValue {
    JSON::parse(s).unwrap()
}

fn get(o: &JsValue, k: &str) -> JsValue {
    Reflect::get(o, &JsValue::from_str(k)).unwrap()
}

fn floats(o: &JsValue, k: &str) -> Vec<f32> {
    let v = get(o, k);
    if let Some(a) = v.dyn_ref::<Float32Array>() {
        a.to_vec()
    } else {
        v.dyn_into::<Array>().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
    }
}

async fn fetch_json(url: &str) -> JsValue {
    let f: Function = js_sys::global()
        .unchecked_into::<Object>()
        .pipe(|g| Reflect::get(&g, &"fetch".into()).unwrap().unchecked_into());
    let r = JsFuture::from(js_sys::Promise::from(f.call1(&JsValue::NULL, &url.into()).unwrap())).await.unwrap();
    assert!(get(&r, "ok").as_bool().unwrap(), "could not fetch {url}: start tests/browser/serve.py");
    let text: Function = get(&r, "text").unchecked_into();
    let t = JsFuture::from(js_sys::Promise::from(text.call0(&r).unwrap())).await.unwrap();
    JSON::parse(&t.as_string().unwrap()).unwrap()
}

async fn fetch_bytes(url: &str) -> Vec<u8> {
    let f: Function = Reflect::get(&js_sys::global(), &"fetch".into()).unwrap().unchecked_into();
    let r = JsFuture::from(js_sys::Promise::from(f.call1(&JsValue::NULL, &url.into()).unwrap())).await.unwrap();
    assert!(get(&r, "ok").as_bool().unwrap(), "could not fetch {url}: start tests/browser/serve.py");
    let ab: Function = get(&r, "arrayBuffer").unchecked_into();
    let b = JsFuture::from(js_sys::Promise::from(ab.call0(&r).unwrap())).await.unwrap();
    Uint8Array::new(&b).to_vec()
}

trait Pipe: Sized {
    fn pipe<R>(self, f: impl FnOnce(Self) -> R) -> R {
        f(self)
    }
}
impl<T> Pipe for T {}

async fn generator(backend: &str) -> Result<Generator, JsValue> {
    Generator::from_url(format!("{BASE}build/model-random/"), Some(js(&format!("{{\"backend\":\"{backend}\"}}")))).await
}

async fn run(p: js_sys::Promise) -> Result<JsValue, JsValue> {
    JsFuture::from(p).await
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn message(e: &JsValue) -> String {
    e.dyn_ref::<js_sys::Error>().map(|e| String::from(e.message())).unwrap_or_else(|| format!("not an Error: {e:?}"))
}

/// The wasm engine against native `Salad::generate` / `Salad::edit` on one device kind.
/// The native fixture's generation and edit; with `all`, also without the foot lock,
/// an inpainting, a timeline and the mirror (on the CPU backend: those run the same
/// kernels, and each takes minutes on the software WebGPU adapter of CI).
async fn parity(g: &Generator, tol: f32, all: bool) {
    let fx = fetch_json(&format!("{BASE}target/browser-fixture/reference.json")).await;
    let req = get(&fx, "request");
    let m = run(g.generate(req.clone(), None)).await.expect("generate");
    let want = get(&fx, "generate");
    let dj = max_diff(&floats(&m, "joints"), &floats(&want, "joints"));
    let df = max_diff(&floats(&m, "features"), &floats(&want, "features"));
    let da = max_diff(&floats(&get(&m, "attention"), "data"), &floats(&get(&want, "attention"), "data"));
    assert!(
        dj < tol && df < tol && da < tol,
        "generate differs from native: joints {dj}, features {df}, attention {da}"
    );
    let er = get(&fx, "edit");
    // The native EditRequest flattens the source request; the wasm API takes the same shape.
    let r = run(g.edit(er, None)).await.expect("edit");
    let ds = max_diff(&floats(&get(&r, "source"), "joints"), &floats(&get(&fx, "edit_source"), "joints"));
    let de = max_diff(&floats(&get(&r, "edited"), "joints"), &floats(&get(&fx, "edit_edited"), "joints"));
    assert!(ds < tol && de < tol, "edit differs from native: source {ds}, edited {de}");
    if !all {
        return;
    }
    // The same request with the foot lock off.
    let _ = Reflect::set(&req, &JsValue::from_str("foot_lock"), &JsValue::FALSE);
    let raw = run(g.generate(req, None)).await.expect("generate without the foot lock");
    let dr = max_diff(&floats(&raw, "joints"), &floats(&get(&fx, "generate_no_foot_lock"), "joints"));
    assert!(dr < tol, "generate without the foot lock differs from native: joints {dr}");
    // Inpainting the native motion, a timeline, and the mirror.
    let ir = get(&fx, "inpaint_request");
    let _ = Reflect::set(&ir, &JsValue::from_str("source"), &want);
    let inp = run(g.inpaint(ir, None)).await.expect("inpaint");
    let di = max_diff(&floats(&inp, "joints"), &floats(&get(&fx, "inpaint"), "joints"));
    let long = run(g.timeline(get(&fx, "timeline_request"), None)).await.expect("timeline");
    let dt = max_diff(&floats(&long, "joints"), &floats(&get(&fx, "timeline"), "joints"));
    let mirrored = g.reflect(&want).expect("reflect");
    let dm = max_diff(&floats(&mirrored, "joints"), &floats(&get(&fx, "reflect"), "joints"));
    assert!(di < tol && dt < tol && dm < 1e-5, "inpaint {di}, timeline {dt}, reflect {dm} differ from native");
}

#[wasm_bindgen_test]
async fn cpu_parity_with_native() {
    let g = generator("cpu").await.expect("model loads");
    assert_eq!(g.backend(), "cpu");
    parity(&g, 1e-3, true).await;
}

#[wasm_bindgen_test]
async fn webgpu_parity_with_native() {
    match generator("webgpu").await {
        Ok(g) => {
            assert_eq!(g.backend(), "webgpu");
            parity(&g, 2e-3, false).await;
        }
        Err(e) => {
            let m = message(&e);
            assert!(option_env!("SALAD_EXPECT_WEBGPU").is_none(), "WebGPU was expected: {m}");
            assert!(m.contains("WebGPU"), "{m}");
            wasm_bindgen_test::console_log!("webgpu parity skipped: {m}");
        }
    }
}

#[wasm_bindgen_test]
async fn full_small_generation_and_exports() {
    let g = generator("cpu").await.unwrap();
    assert!(!g.backend_reason().is_empty());
    let calls = std::rc::Rc::new(std::cell::Cell::new(0u32));
    let c = calls.clone();
    let cb = Closure::<dyn FnMut(u32, u32) -> bool>::new(move |done: u32, total: u32| {
        assert_eq!(total, 6);
        c.set(done);
        true
    });
    let m = run(g.generate(
        js(r#"{"prompt":"a person jumps","frames":48,"steps":6,"guidance":5,"seed":3}"#),
        Some(cb.as_ref().clone()),
    ))
    .await
    .unwrap();
    assert_eq!(calls.get(), 6);
    assert_eq!(get(&m, "frames").as_f64(), Some(48.0));
    assert_eq!(get(&m, "fps").as_f64(), Some(20.0));
    assert_eq!(floats(&m, "joints").len(), 48 * 66);
    assert_eq!(floats(&m, "features").len(), 48 * 263);
    let a = get(&m, "attention");
    let words: Vec<String> =
        get(&a, "words").dyn_into::<Array>().unwrap().iter().map(|w| w.as_string().unwrap()).collect();
    assert_eq!(words, ["a", "person", "jumps"]);
    assert_eq!(floats(&a, "data").len(), 7 * 12 * 3);
    assert!(floats(&m, "joints").iter().all(|v| v.is_finite()));
    let bvh = to_bvh(&m).unwrap();
    assert!(bvh.starts_with("HIERARCHY"), "{}", &bvh[..40.min(bvh.len())]);
    assert!(bvh.contains("Frames: 48"));
    let j = JSON::parse(&to_json(&m).unwrap()).unwrap();
    assert_eq!(get(&j, "frames").as_f64(), Some(48.0));
    let npy: Uint8Array = to_npy(&m, None).unwrap();
    assert_eq!(&npy.to_vec()[..6], b"\x93NUMPY");
    let npy2 = to_npy(&m, Some("joints".into())).unwrap();
    assert!(npy2.length() > 48 * 66 * 4);
    // The same seed gives the same motion.
    let m2 = run(g.generate(js(r#"{"prompt":"a person jumps","frames":48,"steps":6,"guidance":5,"seed":3}"#), None))
        .await
        .unwrap();
    assert_eq!(max_diff(&floats(&m, "joints"), &floats(&m2, "joints")), 0.0);
}

#[wasm_bindgen_test]
async fn bad_arguments_are_errors_and_the_generator_survives() {
    let g = generator("cpu").await.unwrap();
    let gen_cases = [
        (JsValue::from(3), "takes one object"),
        (js(r#"{"frames":40}"#), "prompt"),
        (js(r#"{"prompt":"a person walks"}"#), "frames"),
        (js(r#"{"prompt":"a person walks","frames":41}"#), "multiple of 4"),
        (js(r#"{"prompt":"a person walks","frames":400}"#), "between"),
        (js(r#"{"prompt":"a person walks","frames":-4}"#), "frames"),
        (js(r#"{"prompt":"a person walks","frames":40,"steps":0}"#), "steps"),
        (js(r#"{"prompt":"a person walks","frames":40,"guidance":-1}"#), "guidance"),
        (js(r#"{"prompt":"a person walks","frames":40,"guidance":"high"}"#), "guidance"),
        (js(r#"{"prompt":"a person walks","frames":40,"sed":1}"#), "sed"),
        (js(r#"{"prompt":"","frames":40}"#), ""),
        (js(&format!(r#"{{"prompt":"{}","frames":40}}"#, "walk ".repeat(100))), ""),
    ];
    for (req, want) in gen_cases {
        let shown = format!("{:?}", JSON::stringify(&req).ok());
        let e = run(g.generate(req, None)).await.expect_err(&format!("{shown} should fail"));
        let m = message(&e);
        assert!(!m.is_empty() && m.contains(want), "{shown}: {m}");
    }
    let nan = js(r#"{"prompt":"a person walks","frames":40}"#);
    Reflect::set(&nan, &"guidance".into(), &JsValue::from(f64::NAN)).unwrap();
    assert!(message(&run(g.generate(nan, None)).await.unwrap_err()).contains("guidance"));
    let e = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":2}"#), Some(JsValue::from(5))))
        .await
        .unwrap_err();
    assert!(message(&e).contains("callback"));
    let edit_cases = [
        (r#"{"kind":"teleport"}"#, "teleport"),
        (r#"{"kind":"word_swap","target":"a person runs fast forward","source_fraction":0.5}"#, "same number of words"),
        (r#"{"kind":"word_swap","target":"a person runs","source_fraction":2}"#, "fraction"),
        (r#"{"kind":"reweight","word":"dance","scale":1}"#, "not in the prompt"),
        (r#"{"kind":"reweight","word":"walks","scale":5}"#, "between -3 and 3"),
        (r#"{"kind":"mirror","mode":"sideways"}"#, "sideways"),
        (r#"{"kind":"refine"}"#, "target"),
    ];
    for (edit, want) in edit_cases {
        let req = js(&format!(r#"{{"prompt":"a person walks","frames":40,"steps":2,"edit":{edit}}}"#));
        let e = run(g.edit(req, None)).await.expect_err(edit);
        let m = message(&e);
        assert!(m.contains(want), "{edit}: {m}");
    }
    assert!(message(&run(g.edit(js(r#"{"prompt":"a person walks","frames":40}"#), None)).await.unwrap_err())
        .contains("edit"));
    // A motion to edit instead of frames (DDIM inversion): not both, and one with features.
    let walk = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":1}"#), None)).await.unwrap();
    let capture = motion_from_bvh(&JsValue::from(to_bvh(&walk).unwrap()), Some("walk.bvh".into())).unwrap();
    let with = |body: &str, source: &JsValue| {
        let r = js(body);
        Reflect::set(&r, &"source".into(), source).unwrap();
        r
    };
    let both =
        with(r#"{"prompt":"a person walks","frames":40,"steps":2,"edit":{"kind":"mirror","mode":"all"}}"#, &capture);
    assert!(message(&run(g.edit(both, None)).await.unwrap_err()).contains("not both"));
    let bare = with(r#"{"prompt":"a person walks","steps":2,"edit":{"kind":"mirror","mode":"all"}}"#, &js("{}"));
    assert!(message(&run(g.edit(bare, None)).await.unwrap_err()).contains("edit's source"));
    let short = with(r#"{"prompt":"a person walks","steps":2,"edit":{"kind":"mirror","mode":"all"}}"#, &capture);
    let e = message(&run(g.edit(short, None)).await.unwrap_err());
    assert!(e.contains("an edit takes 40 to 196"), "a 39-frame capture: {e}");
    assert!(message(&motion_from_bvh(&JsValue::from(1), None).unwrap_err()).contains("bytes"));
    let e =
        message(&motion_from_bvh(&JsValue::from("HIERARCHY\nROOT x\n{ nonsense"), Some("bad.bvh".into())).unwrap_err());
    assert!(e.contains("bad.bvh") && e.contains("line 3"), "{e}");
    // Cancel through the callback, then through cancel().
    let stop = Closure::<dyn FnMut(u32, u32) -> bool>::new(|done: u32, _t: u32| done < 2);
    let e = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":5}"#), Some(stop.as_ref().clone())))
        .await
        .unwrap_err();
    assert_eq!(get(&e, "name").as_string().as_deref(), Some("AbortError"));
    let p = g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":5}"#), None);
    // A second run while one is going is refused.
    let busy = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":1}"#), None)).await.unwrap_err();
    assert!(message(&busy).contains("already running"), "{}", message(&busy));
    g.cancel();
    let e = run(p).await.unwrap_err();
    assert_eq!(get(&e, "name").as_string().as_deref(), Some("AbortError"), "{}", message(&e));
    // Exports refuse what is not a motion.
    assert!(message(&to_bvh(&js("{}")).unwrap_err()).contains("frames"));
    assert!(message(&to_bvh(&JsValue::from(1)).unwrap_err()).contains("motion"));
    assert!(message(&to_bvh(&js(r#"{"frames":2,"fps":20,"joints":[1,2,3]}"#)).unwrap_err()).contains("joint values"));
    // Still usable.
    let m = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":2}"#), None)).await.unwrap();
    assert_eq!(get(&m, "frames").as_f64(), Some(40.0));
}

#[wasm_bindgen_test]
async fn bad_inpaint_and_timeline_requests_are_errors() {
    let g = generator("cpu").await.unwrap();
    let m = run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":2}"#), None)).await.unwrap();
    let with_source = |body: &str| {
        let r = js(body);
        let _ = Reflect::set(&r, &JsValue::from_str("source"), &m);
        r
    };
    let cases = [
        (with_source(r#"{"prompt":"a person sits","keep":{}}"#), "nothing is kept"),
        (with_source(r#"{"prompt":"a person sits","keep":{"frames":[[0,400]]}}"#), "0-400"),
        (with_source(r#"{"prompt":"a person sits","keep":{"parts":["tail"]}}"#), "tail"),
        (with_source(r#"{"prompt":"a person sits","keep":{"parts":["legs"]},"sed":1}"#), "unknown field `sed`"),
        (js(r#"{"prompt":"a person sits","keep":{"parts":["legs"]}}"#), "source"),
    ];
    for (r, want) in cases {
        let e = run(g.inpaint(r, None)).await.unwrap_err();
        assert!(message(&e).contains(want), "{want}: {}", message(&e));
    }
    let long = [
        (js(r#"{"segments":[{"prompt":"a person walks","start":0,"end":600}]}"#), "at most 120"),
        (js(r#"{"segments":[]}"#), "at least one segment"),
        (
            js(r#"{"segments":[{"prompt":"a person walks","start":0,"end":4},{"prompt":"run","start":5,"end":8}]}"#),
            "segment 2",
        ),
    ];
    for (r, want) in long {
        let e = run(g.timeline(r, None)).await.unwrap_err();
        assert!(message(&e).contains(want), "{want}: {}", message(&e));
    }
    assert!(g.reflect(&js(r#"{"fps":20,"frames":1,"joints":[]}"#)).is_err());
    // Still usable.
    assert!(run(g.generate(js(r#"{"prompt":"a person walks","frames":40,"steps":2}"#), None)).await.is_ok());
}

#[wasm_bindgen_test]
async fn bad_bundles_and_options_are_errors() {
    let e = Generator::from_url(format!("{BASE}build/model-random/"), Some(js(r#"{"backend":"tpu"}"#)))
        .await
        .err()
        .unwrap();
    assert!(message(&e).contains("backend"), "{}", message(&e));
    let e = Generator::from_url(format!("{BASE}no/such/model/"), None).await.err().unwrap();
    assert!(message(&e).contains("404") || message(&e).contains("download"), "{}", message(&e));
    let e = Generator::from_files(JsValue::from(1), None).await.err().unwrap();
    assert!(message(&e).contains("Map"), "{}", message(&e));
    let e = Generator::from_files(js("{}"), Some(js(r#"{"backend":"cpu"}"#))).await.err().unwrap();
    assert!(message(&e).contains("missing"), "{}", message(&e));
    let e = Generator::from_files(js(r#"{"model.json":"x"}"#), Some(js(r#"{"backend":"cpu"}"#))).await.err().unwrap();
    assert!(message(&e).contains("Uint8Array"), "{}", message(&e));
    let files = Object::new();
    Reflect::set(&files, &"model.json".into(), &Uint8Array::from(&b"{\"format\":1}"[..])).unwrap();
    let e = Generator::from_files(files.into(), Some(js(r#"{"backend":"cpu"}"#))).await.err().unwrap();
    assert!(message(&e).contains("manifest"), "{}", message(&e));
}

/// The download events a `fromUrl` reported: `(file, cached)` per event, and the last `loaded`/`total`.
async fn load_recorded(url: &str, options: &str) -> Result<(Generator, Vec<(String, bool)>, f64, f64), JsValue> {
    let events = Array::new();
    let record =
        Function::new_with_args("events", "return (p) => { events.push(p); }").call1(&JsValue::NULL, &events).unwrap();
    let o = js(options);
    Reflect::set(&o, &"onProgress".into(), &record).unwrap();
    let g = Generator::from_url(url.to_string(), Some(o)).await?;
    let mut seen = Vec::new();
    let (mut loaded, mut total) = (0.0, 0.0);
    for e in events.iter().filter(|e| get(e, "phase").as_string().as_deref() == Some("download")) {
        seen.push((get(&e, "file").as_string().unwrap(), get(&e, "cached").as_bool().unwrap()));
        loaded = get(&e, "loaded").as_f64().unwrap();
        total = get(&e, "total").as_f64().unwrap();
    }
    Ok((g, seen, loaded, total))
}

async fn cached_urls() -> Vec<String> {
    let caches = get(&js_sys::global(), "caches");
    let open: Function = get(&caches, "open").unchecked_into();
    let c = run(open.call1(&caches, &"salad-model".into()).unwrap().into()).await.unwrap();
    let keys: Function = get(&c, "keys").unchecked_into();
    let reqs: Array = run(keys.call0(&c).unwrap().into()).await.unwrap().unchecked_into();
    reqs.iter().map(|r| get(&r, "url").as_string().unwrap()).collect()
}

/// fromUrl downloads every file once, keeps it in the Cache API under its
/// checksum, reads it from there the next time (same motion), refuses a corrupt
/// file by its checksum without caching it, and `cache: false` bypasses the cache.
#[wasm_bindgen_test]
async fn bundles_are_cached_by_checksum() {
    Generator::clear_cache().await.unwrap();
    let url = format!("{BASE}build/model-random/");
    let (g1, first, loaded, total) = load_recorded(&url, r#"{"backend":"cpu"}"#).await.unwrap();
    assert!(!first.is_empty() && first.iter().all(|(_, c)| !c), "a first load downloads: {first:?}");
    assert_eq!(loaded, total, "the combined progress reaches the total");
    let files: std::collections::BTreeSet<_> = first.iter().map(|(f, _)| f.clone()).collect();
    assert_eq!(files.len(), 7, "all seven files report progress: {files:?}");
    let urls = cached_urls().await;
    assert_eq!(urls.len(), 8, "seven files and the manifest are cached: {urls:?}");
    assert!(urls.iter().filter(|u| u.contains("?sha256=")).count() == 7, "{urls:?}");

    let (g2, second, _, _) = load_recorded(&url, r#"{"backend":"cpu"}"#).await.unwrap();
    assert!(second.len() == 7 && second.iter().all(|(_, c)| *c), "a second load reads the cache: {second:?}");
    let req = r#"{"prompt":"a person walks forward","frames":40,"steps":2,"seed":3}"#;
    let a = run(g1.generate(js(req), None)).await.unwrap();
    let b = run(g2.generate(js(req), None)).await.unwrap();
    assert_eq!(floats(&a, "joints"), floats(&b, "joints"), "the cached bundle makes the same motion");

    let e = load_recorded(&format!("{BASE}target/browser-fixture/corrupt-model/"), r#"{"backend":"cpu"}"#)
        .await
        .err()
        .expect("a corrupt bundle is refused");
    assert!(message(&e).contains("Std.npy is corrupt"), "{}", message(&e));
    assert!(!cached_urls().await.iter().any(|u| u.contains("corrupt-model")), "nothing of it is cached");

    let (_, third, _, _) = load_recorded(&url, r#"{"backend":"cpu","cache":false}"#).await.unwrap();
    assert!(third.iter().all(|(_, c)| !c), "cache: false downloads again: {third:?}");
    let e = Generator::from_url(url, Some(js(r#"{"cache":"yes"}"#))).await.err().unwrap();
    assert!(message(&e).contains("option cache"), "{}", message(&e));
}

/// `{ onProgress, signal }`: an AbortSignal aborted before the run rejects at once,
/// one aborted during it stops after the current step; both reject with an
/// AbortError and leave the generator usable. A signal that is not one is an error.
#[wasm_bindgen_test]
async fn abort_signals_stop_runs() {
    let g = generator("cpu").await.unwrap();
    let req = r#"{"prompt":"a person walks forward","frames":40,"steps":20,"seed":1}"#;
    // (controller, options): onProgress counts steps and aborts after `at` of them.
    let make = Function::new_with_args(
        "at",
        "const c = new AbortController(); const o = { steps: 0, signal: c.signal, \
         onProgress: (d) => { o.steps = d; if (d >= at) c.abort(); } }; if (at === 0) c.abort(); return o;",
    );
    let before = make.call1(&JsValue::NULL, &0.into()).unwrap();
    let e = run(g.generate(js(req), Some(before.clone()))).await.err().expect("an aborted signal rejects");
    assert_eq!(get(&e, "name").as_string().as_deref(), Some("AbortError"));
    assert_eq!(get(&before, "steps").as_f64(), Some(0.0), "nothing ran");
    let during = make.call1(&JsValue::NULL, &2.into()).unwrap();
    let e = run(g.edit(js(&req.replace('}', r#","edit":{"kind":"mirror","mode":"all"}}"#)), Some(during.clone())))
        .await
        .err()
        .expect("aborting rejects");
    assert_eq!(get(&e, "name").as_string().as_deref(), Some("AbortError"));
    assert_eq!(get(&during, "steps").as_f64(), Some(2.0), "stopped after the step that aborted");
    let e = run(g.generate(js(req), Some(js(r#"{"signal":5}"#)))).await.err().unwrap();
    assert!(message(&e).contains("AbortSignal"), "{}", message(&e));
    let e = run(g.generate(js(req), Some(js("7")))).await.err().unwrap();
    assert!(message(&e).contains("progress callback"), "{}", message(&e));
    let m = run(g.generate(js(&req.replace("20", "2")), None)).await.unwrap();
    assert_eq!(get(&m, "frames").as_f64(), Some(40.0), "the generator is usable after an abort");
}

/// Guidance on two generators, as salad-web/worker's two workers run it: the
/// unconditional half of every step from the other generator's
/// `unconditionalVelocity` gives the one-generator motion; a helper that gives the
/// wrong thing is an error and the generator stays usable; inpainting and timelines
/// split the same way.
#[wasm_bindgen_test]
async fn guidance_split_over_two_generators_matches() {
    let g = generator("cpu").await.unwrap();
    let other: JsValue = generator("cpu").await.unwrap().into();
    let req = r#"{"prompt":"a person walks forward and waves","frames":48,"steps":4,"guidance":6,"seed":9}"#;
    let one = run(g.generate(js(req), None)).await.unwrap();
    let steps = Array::new();
    let options = Function::new_with_args(
        "g, steps",
        "return { unconditional: (z, d, t, f) => g.unconditionalVelocity(z, d, t, f), onProgress: (d) => { steps.push(d); } };",
    )
    .call2(&JsValue::NULL, &other, &steps)
    .unwrap();
    let two = run(g.generate(js(req), Some(options.clone()))).await.unwrap();
    assert_eq!(steps.length(), 4, "progress after every step");
    let d = max_diff(&floats(&one, "joints"), &floats(&two, "joints"));
    assert!(d < 1e-4, "joints differ by {d}");
    let (a, b) = (get(&one, "attention"), get(&two, "attention"));
    assert!(max_diff(&floats(&a, "data"), &floats(&b, "data")) < 1e-5, "the heat map is the conditional branch's");
    for (helper, says) in [
        ("return { unconditional: () => Promise.resolve(new Float32Array(3)) }", "3 values"),
        ("return { unconditional: () => Promise.reject(new Error('gone')) }", "gone"),
        ("return { unconditional: 5 }", "option unconditional"),
    ] {
        let o = Function::new_no_args(helper).call0(&JsValue::NULL).unwrap();
        let e = run(g.generate(js(req), Some(o))).await.err().expect(helper);
        assert!(message(&e).contains(says), "{helper}: {}", message(&e));
    }
    let again = run(g.generate(js(req), None)).await.unwrap();
    assert_eq!(floats(&again, "joints"), floats(&one, "joints"), "usable after the errors");

    // Inpainting and a timeline of two windows split the same way.
    let inpaint = Function::new_with_args(
        "m",
        "return { prompt: 'a person waves', source: m, keep: { parts: ['lower'] }, steps: 4, guidance: 6, seed: 1 };",
    )
    .call1(&JsValue::NULL, &one)
    .unwrap();
    let alone = run(g.inpaint(inpaint.clone(), None)).await.unwrap();
    let split = run(g.inpaint(inpaint, Some(options.clone()))).await.unwrap();
    let d = max_diff(&floats(&alone, "joints"), &floats(&split, "joints"));
    assert!(d < 1e-4, "an inpainting split over two generators differs by {d}");
    let timeline = r#"{"segments":[{"prompt":"a person walks","start":0,"end":6},{"prompt":"a person waves","start":6,"end":12}],"steps":3,"guidance":6,"seed":4}"#;
    let alone = run(g.timeline(js(timeline), None)).await.unwrap();
    let split = run(g.timeline(js(timeline), Some(options.clone()))).await.unwrap();
    let d = max_diff(&floats(&alone, "joints"), &floats(&split, "joints"));
    assert!(d < 1e-4, "a timeline split over two generators differs by {d}");

    // generateBatch: each motion of a batch (other lengths and seeds beside it) is its
    // own generation, on one generator and split over two.
    let other_req = r#"{"prompt":"a person jumps","frames":40,"steps":4,"guidance":6,"seed":2}"#;
    let second = run(g.generate(js(other_req), None)).await.unwrap();
    let batch = js(&format!("[{req},{other_req}]"));
    for options in [None, Some(options.clone())] {
        let ms: Array = run(g.generate_batch(batch.clone(), options)).await.unwrap().unchecked_into();
        assert_eq!(ms.length(), 2);
        for (m, alone) in ms.iter().zip([&one, &second]) {
            let d = max_diff(&floats(&m, "joints"), &floats(alone, "joints"));
            assert!(d < 1e-4, "a batched motion differs from its own generation by {d}");
        }
    }
    for (bad, says) in [
        ("[]".to_string(), "1 to 8"),
        ("{}".to_string(), "array"),
        (format!("[{}]", vec![req; 9].join(",")), "1 to 8"),
        (format!("[{req},{}]", other_req.replace("\"steps\":4", "\"steps\":5")), "share steps"),
        (format!("[{req},{{\"prompt\":\"x\",\"frames\":41}}]"), "multiple of 4"),
    ] {
        let e = run(g.generate_batch(js(&bad), None)).await.err().expect(&bad);
        assert!(message(&e).contains(says), "{bad}: {}", message(&e));
    }
}

/// The served text encoder compiled to wasm32 gives the native numbers.
#[wasm_bindgen_test]
async fn text_encoder_matches_native() {
    use salad::text::weights::{MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE};
    let dir = format!("{BASE}build/model-random/");
    let manifest = fetch_bytes(&format!("{dir}{MANIFEST_FILE}")).await;
    let weights = fetch_bytes(&format!("{dir}{WEIGHTS_F16_FILE}")).await;
    let tokenizer = fetch_bytes(&format!("{dir}{TOKENIZER_FILE}")).await;
    let fx = fetch_json(&format!("{BASE}target/browser-fixture/reference.json")).await;
    let cases = get(&fx, "text").dyn_into::<Array>().unwrap();
    assert!(cases.length() >= 3, "the fixture holds the text cases");
    #[allow(deprecated)]
    for dev in [burn::tensor::Device::flex(), burn::tensor::Device::ndarray()] {
        let enc =
            salad::text::TextEncoder::from_served_bytes(&manifest, &weights, &tokenizer, &dev).expect("encoder loads");
        for c in cases.iter() {
            let prompt = get(&c, "text").as_string().unwrap();
            let f = enc.encode(&prompt).expect("encodes");
            let ids: Vec<u32> =
                get(&c, "ids").dyn_into::<Array>().unwrap().iter().map(|v| v.as_f64().unwrap() as u32).collect();
            assert_eq!(f.tokens[0].ids, ids, "{prompt}: token ids");
            let hidden: Vec<f32> = f.hidden.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
            let d = max_diff(&hidden, &floats(&c, "hidden"));
            assert!(d < 1e-4, "{prompt}: hidden states differ from native by {d}");
        }
    }
    // A corrupt weights file is refused by its checksum.
    let mut bad = weights.clone();
    let n = bad.len() / 2;
    bad[n] ^= 0xff;
    let e = salad::text::TextEncoder::from_served_bytes(&manifest, &bad, &tokenizer, &burn::tensor::Device::flex())
        .unwrap_err();
    assert!(e.to_string().to_lowercase().contains("sha") || e.to_string().contains("checksum"), "{e}");
}

/// The module's memory after 100 generations (and a bad request every tenth) is
/// where ten generations left it: nothing a generation or an error allocates
/// outlives it. Wasm memory only grows, so growth is what a leak would show.
#[wasm_bindgen_test]
async fn memory_stays_flat_over_100_generations() {
    let g = generator("cpu").await.unwrap();
    let bytes = || {
        let memory: js_sys::WebAssembly::Memory = wasm_bindgen::memory().unchecked_into();
        memory.buffer().unchecked_into::<js_sys::ArrayBuffer>().byte_length() as f64
    };
    let once = |seed: u32| {
        let req = format!(r#"{{"prompt":"a person walks forward","frames":40,"steps":2,"guidance":5,"seed":{seed}}}"#);
        g.generate(js(&req), None)
    };
    for seed in 0..10 {
        run(once(seed)).await.unwrap();
    }
    let warm = bytes();
    for seed in 10..110 {
        let m = run(once(seed)).await.unwrap();
        assert_eq!(get(&m, "frames").as_f64(), Some(40.0));
        if seed % 10 == 0 {
            let bad = r#"{"prompt":"a person walks","frames":41,"steps":2,"seed":1}"#;
            assert!(run(g.generate(js(bad), None)).await.is_err());
        }
    }
    let after = bytes();
    wasm_bindgen_test::console_log!(
        "wasm memory: {:.1} MB after 10 generations, {:.1} MB after 110",
        warm / 1e6,
        after / 1e6
    );
    assert!(after <= warm + 2.0 * 1024.0 * 1024.0, "memory grew from {warm} to {after} bytes over 100 generations");
}
