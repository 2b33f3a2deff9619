//! The BVH text format: a HIERARCHY of joints (OFFSET, CHANNELS, nested JOINTs
//! and End Sites), then MOTION with `Frames:`, `Frame Time:` and one line of
//! channel values per frame. Written here rather than taken from `bvh_anim`,
//! whose parser pulls `lexical` 6 (RUSTSEC-2023-0055/0086) into every build, the
//! browser's included; `tests/bvh_parser.rs` checks it against `bvh_anim` on the
//! shared files. Values are read as `f32`, as that reader did.

use super::BvhError;

/// One channel of a joint: a rotation or a translation about/along one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    pub rotation: bool,
    pub axis: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Index of the parent in the depth-first joint list.
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// The End Site's offset, for a leaf joint that has one.
    pub end: Option<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// Depth-first, parents first; their channels in this order make up a frame.
    pub joints: Vec<Joint>,
    pub frame_time: f64,
    /// One row of every joint's channel values per frame.
    pub frames: Vec<Vec<f32>>,
}

/// Whitespace-separated words with the line each is on.
struct Words<'a> {
    words: Vec<(usize, &'a str)>,
    at: usize,
}

impl<'a> Words<'a> {
    fn new(text: &'a str) -> Self {
        let words = text.lines().enumerate().flat_map(|(i, l)| l.split_whitespace().map(move |w| (i + 1, w))).collect();
        Words { words, at: 0 }
    }

    fn line(&self) -> usize {
        self.words.get(self.at.min(self.words.len().saturating_sub(1))).map_or(1, |w| w.0)
    }

    fn fail<T>(&self, what: impl std::fmt::Display) -> Result<T, BvhError> {
        Err(BvhError::Syntax { line: self.line(), message: what.to_string() })
    }

    fn next(&mut self, expected: &str) -> Result<&'a str, BvhError> {
        match self.words.get(self.at) {
            Some(&(_, w)) => {
                self.at += 1;
                Ok(w)
            }
            None => self.fail(format!("the file ends where {expected} should be")),
        }
    }

    fn peek(&self) -> Option<&'a str> {
        self.words.get(self.at).map(|w| w.1)
    }

    fn keyword(&mut self, k: &str) -> Result<(), BvhError> {
        let w = self.next(k)?;
        if w.eq_ignore_ascii_case(k) {
            return Ok(());
        }
        self.at -= 1;
        self.fail(format!("expected {k}, found {w:?}"))
    }

    fn number<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, BvhError> {
        let w = self.next(what)?;
        match w.parse() {
            Ok(v) => Ok(v),
            Err(_) => {
                self.at -= 1;
                self.fail(format!("{what} must be a number, found {w:?}"))
            }
        }
    }

    fn offset(&mut self) -> Result<[f64; 3], BvhError> {
        self.keyword("OFFSET")?;
        let mut o = [0.0; 3];
        for v in &mut o {
            *v = self.number::<f32>("an OFFSET value")? as f64;
        }
        Ok(o)
    }
}

fn channel(name: &str) -> Option<Channel> {
    let n = name.to_ascii_lowercase();
    let axis = match n.as_bytes().first()? {
        b'x' => 0,
        b'y' => 1,
        b'z' => 2,
        _ => return None,
    };
    match &n[1..] {
        "rotation" => Some(Channel { rotation: true, axis }),
        "position" => Some(Channel { rotation: false, axis }),
        _ => None,
    }
}

/// A joint's block after its name: `{ OFFSET … CHANNELS … (JOINT … | End Site { … })* }`.
fn joint(w: &mut Words, name: String, parent: Option<usize>, out: &mut Vec<Joint>) -> Result<(), BvhError> {
    w.keyword("{")?;
    let offset = w.offset()?;
    let mut channels = Vec::new();
    if w.peek().is_some_and(|k| k.eq_ignore_ascii_case("CHANNELS")) {
        w.keyword("CHANNELS")?;
        let n: usize = w.number("the channel count")?;
        for _ in 0..n {
            let c = w.next("a channel name")?;
            match channel(c) {
                Some(ch) => channels.push(ch),
                None => {
                    w.at -= 1;
                    return w.fail(format!("unknown channel {c:?} (Xposition … Zrotation)"));
                }
            }
        }
    }
    let me = out.len();
    out.push(Joint { name, parent, offset, channels, end: None });
    loop {
        let k = w.next("JOINT, End Site or }")?;
        if k == "}" {
            return Ok(());
        } else if k.eq_ignore_ascii_case("JOINT") {
            let name = w.next("a joint name")?.to_string();
            joint(w, name, Some(me), out)?;
        } else if k.eq_ignore_ascii_case("End") {
            w.keyword("Site")?;
            w.keyword("{")?;
            out[me].end = Some(w.offset()?);
            w.keyword("}")?;
        } else {
            w.at -= 1;
            return w.fail(format!("expected JOINT, End Site or }}, found {k:?}"));
        }
    }
}

pub fn parse(text: &str) -> Result<Parsed, BvhError> {
    let mut w = Words::new(text);
    w.keyword("HIERARCHY")?;
    let mut joints = Vec::new();
    while w.peek().is_some_and(|k| k.eq_ignore_ascii_case("ROOT")) {
        w.keyword("ROOT")?;
        let name = w.next("the root's name")?.to_string();
        joint(&mut w, name, None, &mut joints)?;
    }
    if joints.is_empty() {
        return w.fail("no ROOT joint");
    }
    w.keyword("MOTION")?;
    w.keyword("Frames:")?;
    let count: usize = w.number("the frame count")?;
    w.keyword("Frame")?;
    w.keyword("Time:")?;
    let frame_time: f64 = w.number("the frame time")?;
    if !(frame_time.is_finite() && frame_time > 0.0) {
        w.at -= 1;
        return w.fail("the frame time must be positive");
    }
    let width: usize = joints.iter().map(|j| j.channels.len()).sum();
    // Rows by line: a short or long line is named, not silently re-wrapped.
    let rows: Vec<(usize, Vec<&str>)> = {
        let first = w.words.get(w.at).map_or(usize::MAX, |x| x.0);
        let mut rows: Vec<(usize, Vec<&str>)> = Vec::new();
        for &(line, word) in &w.words[w.at..] {
            match rows.last_mut() {
                Some((l, r)) if *l == line => r.push(word),
                _ if line >= first => rows.push((line, vec![word])),
                _ => {}
            }
        }
        rows
    };
    if rows.len() != count {
        return w.fail(format!("Frames: says {count}, the file has {} frame lines", rows.len()));
    }
    let mut frames = Vec::with_capacity(count);
    for (line, r) in rows {
        if r.len() != width {
            let message = format!("{} values, the hierarchy has {width} channels", r.len());
            return Err(BvhError::Syntax { line, message });
        }
        let row: Result<Vec<f32>, _> = r.iter().map(|v| v.parse::<f32>()).collect();
        match row {
            Ok(row) => frames.push(row),
            Err(_) => return Err(BvhError::Syntax { line, message: "a value that is not a number".into() }),
        }
    }
    Ok(Parsed { joints, frame_time, frames })
}
