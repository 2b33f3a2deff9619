//! Captions for the dataset builder: HumanML3D-style English sentences built from
//! the sources' labels (Bandai Namco content and style, CMU descriptions, HDM05
//! classes) with the sentence parts of `crate/data/captions.toml`, KIT-ML
//! sentences used verbatim, left/right mirroring, and the `texts/*.txt` line format.
//!
//! Meanings of the less obvious Bandai contents, checked by forward kinematics of the
//! clips: `bye` raises the right hand and waves; `byebye` waves both hands; `guide`
//! extends the right hand forward (showing the way); `respond` raises the left hand high;
//! `call` leans forward, calls out, then waves someone over; `kick` kicks with the right
//! leg; `slash` lifts both hands and swings down (sword); dataset-1 `walk-left/right` are
//! diagonal paths forward-left/right, not turns.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::sync::OnceLock;

/// The sentence parts shipped with the crate; `build-dataset --captions FILE` reads another.
pub const BUILTIN_PARTS: &str = include_str!("../../data/captions.toml");

/// The labels of one clip (Bandai content without the `dataset-N_` prefix).
pub enum Label<'a> {
    Bandai { content: &'a str, style: &'a str },
    Cmu { description: &'a str, sentences: &'a [String] },
    Hdm05 { class: &'a str },
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CaptionError {
    #[error("caption parts: {0}")]
    Parse(String),
    #[error("caption parts: {0}")]
    Invalid(String),
    #[error("unknown Bandai content label '{0}' (no [bandai.\"{0}\"] in the caption parts)")]
    UnknownBandai(String),
    #[error("unknown Bandai style '{0}' (no [style.\"{0}\"] or alias in the caption parts)")]
    UnknownStyle(String),
    #[error("unknown CMU description '{0}' (no [cmu.*] entry for it or for each of its parts)")]
    UnknownCmu(String),
    #[error("unknown HDM05 class '{0}' (no [hdm05.\"{0}\"] in the caption parts)")]
    UnknownHdm05(String),
    /// A `caption#tokens#start#end` line that does not parse.
    #[error("{0}")]
    Line(String),
}

/// The sentences of one clip (or phrase lists while they are put together).
pub type Captions = Vec<String>;

/// One parsed line of a HumanML3D `texts/*.txt` file.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptionLine {
    pub caption: String,
    pub tokens: Vec<String>,
    pub start: f32,
    pub end: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Pattern {
    text: String,
    #[serde(default = "one")]
    weight: u32,
    #[serde(default)]
    once: bool,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Action {
    /// The label of a left-right mirrored copy (HDM05's `kickLFront1Reps` -> `kickRFront1Reps`).
    #[serde(default)]
    mirror: Option<String>,
    #[serde(default)]
    locomotion: bool,
    phrases: Vec<String>,
    #[serde(default)]
    manner: Vec<String>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct Style {
    #[serde(default)]
    aliases: Vec<String>,
    #[serde(default)]
    subjects: Vec<String>,
    #[serde(default)]
    manner: Vec<String>,
    #[serde(default)]
    locomotion: Vec<String>,
}

/// The sentence parts of `captions.toml`: subjects, word orders, and the phrases of
/// every action and style.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptionParts {
    subjects: Vec<String>,
    patterns: Vec<Pattern>,
    #[serde(default)]
    bandai: BTreeMap<String, Action>,
    #[serde(default)]
    cmu: BTreeMap<String, Action>,
    #[serde(default)]
    hdm05: BTreeMap<String, Action>,
    #[serde(default)]
    style: BTreeMap<String, Style>,
}

const SLOTS: [&str; 5] = ["{subject}", "{styled}", "{action}", "{manner}", "{adverb}"];

impl CaptionParts {
    /// Parse and check a `captions.toml` text.
    pub fn from_toml(text: &str) -> Result<Self, CaptionError> {
        let p: CaptionParts = toml::from_str(text).map_err(|e| CaptionError::Parse(e.to_string()))?;
        let bad = |m: String| Err(CaptionError::Invalid(m));
        if p.subjects.is_empty() {
            return bad("`subjects` is empty".into());
        }
        if p.patterns.is_empty() {
            return bad("`patterns` is empty".into());
        }
        for pat in &p.patterns {
            if !pat.text.contains("{action}") {
                return bad(format!("pattern {:?} has no {{action}}", pat.text));
            }
            let mut rest = pat.text.replace("{p}", "");
            for s in SLOTS {
                rest = rest.replace(s, "");
            }
            if rest.contains(['{', '}']) {
                return bad(format!("pattern {:?} has a slot other than {}", pat.text, SLOTS.join(", ")));
            }
            if pat.weight == 0 {
                return bad(format!("pattern {:?} has weight 0", pat.text));
            }
        }
        for (table, m) in [("bandai", &p.bandai), ("cmu", &p.cmu), ("hdm05", &p.hdm05)] {
            for (k, a) in m {
                if a.phrases.iter().all(|s| s.trim().is_empty()) {
                    return bad(format!("[{table}.\"{k}\"] has no phrases"));
                }
                if let Some(s) = a.phrases.iter().chain(&a.manner).find(|s| s.replace("{p}", "").contains(['{', '}'])) {
                    return bad(format!("[{table}.\"{k}\"]: {s:?} has a slot other than {{p}}"));
                }
            }
        }
        Ok(p)
    }

    /// The parts shipped with the crate.
    pub fn builtin() -> &'static CaptionParts {
        static PARTS: OnceLock<CaptionParts> = OnceLock::new();
        PARTS.get_or_init(|| {
            CaptionParts::from_toml(BUILTIN_PARTS).expect("crate/data/captions.toml is checked by the tests")
        })
    }

    /// Every Bandai content label that has captions.
    pub fn bandai_contents(&self) -> impl Iterator<Item = &str> {
        self.bandai.keys().map(String::as_str)
    }
    /// The HDM05 class of a mirrored copy of `class` (itself where the class has no side).
    pub fn mirrored_hdm05_class<'a>(&'a self, class: &'a str) -> &'a str {
        self.hdm05.get(class).and_then(|a| a.mirror.as_deref()).unwrap_or(class)
    }
    /// Every HDM05 class that has captions.
    pub fn hdm05_classes(&self) -> impl Iterator<Item = &str> {
        self.hdm05.keys().map(String::as_str)
    }

    fn style(&self, s: &str) -> Option<&Style> {
        self.style.iter().find(|(k, st)| k.as_str() == s || st.aliases.iter().any(|a| a == s)).map(|(_, st)| st)
    }

    /// Verb phrases, own manner phrases and locomotion flag of a CMU description.
    fn cmu_action(&self, description: &str) -> Result<(Captions, Captions, bool), CaptionError> {
        let d = description.trim().to_lowercase();
        let unknown = || CaptionError::UnknownCmu(description.to_string());
        let whole = |a: &Action| (a.phrases.clone(), a.manner.clone(), a.locomotion);
        if let Some(a) = self.cmu.get(&d) {
            return Ok(whole(a));
        }
        let (setting, rest) = match d.split_once(" - ") {
            Some((s, r)) => (self.cmu.get(s.trim()), r.trim()),
            None => (None, d.as_str()),
        };
        let parts: Vec<&Action> = match self.cmu.get(rest) {
            Some(a) => vec![a],
            None => rest.split(',').map(|p| self.cmu.get(p.trim())).collect::<Option<_>>().ok_or_else(unknown)?,
        };
        let n = parts.iter().map(|a| a.phrases.len()).max().ok_or_else(unknown)?;
        let composed: Vec<String> = (0..n)
            .map(|i| {
                parts.iter().map(|a| a.phrases[i % a.phrases.len()].as_str()).collect::<Vec<_>>().join(" and then ")
            })
            .collect();
        let loco = parts.iter().any(|a| a.locomotion);
        Ok(match setting {
            // "dances ballet", and "dances ballet and does a pirouette and then turns around".
            Some(s) => {
                let mut v = s.phrases.clone();
                v.extend(
                    composed.iter().enumerate().map(|(i, c)| format!("{} and {c}", s.phrases[i % s.phrases.len()])),
                );
                (v, s.manner.clone(), loco || s.locomotion)
            }
            None => (composed, parts[0].manner.clone(), loco),
        })
    }

    /// 4 to 6 distinct captions for one clip (where a take has KIT-ML sentences: those,
    /// verbatim, plus generated ones up to at least 4 and 2 more), deterministic for a seed.
    pub fn captions_for(&self, label: &Label, seed: u64) -> Result<Captions, CaptionError> {
        // Mix the label into the seed (FNV-1a) so one seed does not give every label the same sentence shapes.
        let key = match label {
            Label::Bandai { content, style } => format!("{content}/{style}"),
            Label::Cmu { description, .. } => description.to_string(),
            Label::Hdm05 { class } => class.to_string(),
        };
        let mixed = key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ mixed);
        let plain = Style::default();
        match label {
            Label::Bandai { content, style } => {
                let (c, s) = (strip_prefix(content), strip_prefix(style));
                let a = self.bandai.get(c).ok_or_else(|| CaptionError::UnknownBandai(content.to_string()))?;
                let st = self.style(s).ok_or_else(|| CaptionError::UnknownStyle(style.to_string()))?;
                Ok(self.generate(&mut rng, &a.phrases, &a.manner, a.locomotion, st))
            }
            Label::Hdm05 { class } => {
                let a = self.hdm05.get(*class).ok_or_else(|| CaptionError::UnknownHdm05(class.to_string()))?;
                Ok(self.generate(&mut rng, &a.phrases, &a.manner, a.locomotion, &plain))
            }
            Label::Cmu { description, sentences } => {
                let (vps, manner, loco) = self.cmu_action(description)?;
                let generated = self.generate(&mut rng, &vps, &manner, loco, &plain);
                let mut out: Vec<String> = Vec::new();
                for s in sentences.iter().filter(|s| !s.trim().is_empty()).map(|s| finish(s.trim())) {
                    if !out.contains(&s) {
                        out.push(s);
                    }
                }
                let target = generated.len().max(out.len() + 2);
                for g in generated {
                    if out.len() < target && !out.contains(&g) {
                        out.push(g);
                    }
                }
                Ok(out)
            }
        }
    }

    fn generate(
        &self,
        rng: &mut ChaCha8Rng,
        phrases: &[String],
        own_manner: &[String],
        loco: bool,
        st: &Style,
    ) -> Vec<String> {
        let styled = !st.manner.is_empty();
        let mut manner: Vec<&str> = if styled {
            st.manner.iter().map(String::as_str).collect()
        } else {
            own_manner.iter().map(String::as_str).collect()
        };
        if styled && loco {
            manner.extend(st.locomotion.iter().map(String::as_str));
        }
        let adverbs: Vec<&str> =
            manner.iter().copied().filter(|a| a.ends_with("ly") && !a.contains([' ', ','])).collect();
        let subjects: Vec<&str> = self.subjects.iter().map(String::as_str).collect();
        let styled_subjects: Vec<&str> =
            if st.subjects.is_empty() { subjects.clone() } else { st.subjects.iter().map(String::as_str).collect() };
        let phrases: Vec<&str> = phrases.iter().map(String::as_str).filter(|s| !s.trim().is_empty()).collect();
        let total: u32 = self.patterns.iter().map(|p| p.weight).sum();
        let n = rng.random_range(4..=6usize);
        let mut out = Vec::<String>::new();
        let mut used = vec![false; self.patterns.len()];
        for _ in 0..500 {
            if out.len() >= n {
                break;
            }
            let mut r = rng.random_range(0..total);
            let k = self
                .patterns
                .iter()
                .position(|p| {
                    r < p.weight || {
                        r -= p.weight;
                        false
                    }
                })
                .unwrap_or(0);
            let pat = &self.patterns[k];
            let (subj, styled_subj, vp) = (pick(rng, &subjects), pick(rng, &styled_subjects), pick(rng, &phrases));
            let man = if manner.is_empty() { "" } else { pick(rng, &manner) };
            let adv = if adverbs.is_empty() { "" } else { pick(rng, &adverbs) };
            let needs = |s: &str| pat.text.contains(s);
            if (pat.once && used[k]) || (needs("{manner}") && man.is_empty()) || (needs("{adverb}") && adv.is_empty()) {
                continue;
            }
            if needs("{styled}") && needs("{manner}") && redundant(styled_subj, man) {
                continue;
            }
            used[k] = true;
            let s = finish(&render(&pat.text, subj, styled_subj, vp, man, adv));
            if !out.contains(&s) {
                out.push(s);
            }
        }
        // Few parts (a one-phrase action): fill up with plain sentences.
        for vp in &phrases {
            for subj in &styled_subjects {
                let s = finish(&render("{styled} {action}", subj, subj, vp, "", ""));
                if out.len() < 4 && !out.contains(&s) {
                    out.push(s);
                }
            }
        }
        out
    }
}

/// Fill a pattern: an adverb before "is walking" goes after "is"; a manner phrase
/// starting with "," attaches to the word before it; `{p}` follows the subject used.
fn render(pattern: &str, subject: &str, styled: &str, action: &str, manner: &str, adverb: &str) -> String {
    let mut t = pattern.to_string();
    if let Some(rest) = action.strip_prefix("is ") {
        t = t.replace("{adverb} {action}", &format!("is {adverb} {rest}"));
    }
    if manner.starts_with(',') {
        t = t.replace(" {manner}", "{manner}");
    }
    let who = if t.contains("{styled}") { styled } else { subject };
    t.replace("{subject}", subject)
        .replace("{styled}", styled)
        .replace("{action}", action)
        .replace("{manner}", manner)
        .replace("{adverb}", adverb)
        .replace("{p}", possessive(who))
}

/// Captions of one clip from the shipped sentence parts (see [`CaptionParts::captions_for`]).
pub fn captions_for(label: &Label, seed: u64) -> Result<Captions, CaptionError> {
    CaptionParts::builtin().captions_for(label, seed)
}

fn strip_prefix(s: &str) -> &str {
    s.strip_prefix("dataset-1_").or_else(|| s.strip_prefix("dataset-2_")).unwrap_or(s)
}

fn pick<'a>(rng: &mut ChaCha8Rng, s: &[&'a str]) -> &'a str {
    s[rng.random_range(0..s.len())]
}

fn possessive(subject: &str) -> &'static str {
    let has = |ws: &[&str]| subject.split(' ').any(|w| ws.contains(&w));
    if has(&["woman", "lady", "girl"]) {
        "her"
    } else if has(&["man", "guy", "boy"]) {
        "his"
    } else {
        "their"
    }
}

/// Lowercase first letter, single spaces, final period.
fn finish(s: &str) -> String {
    let mut t = s.split_whitespace().collect::<Vec<_>>().join(" ").replace(" ,", ",");
    while t.ends_with(['.', ',', ';', ':', ' ']) {
        t.pop();
    }
    let mut c = t.chars();
    let first = c.next().map(|f| f.to_lowercase().collect::<String>()).unwrap_or_default();
    format!("{first}{}.", c.as_str())
}

/// Skip "a sad person walks sadly": a subject word that starts a word of the manner phrase.
fn redundant(subject: &str, manner: &str) -> bool {
    subject
        .split(' ')
        .filter(|w| w.len() >= 3 && !["the", "person", "man", "woman"].contains(w))
        .any(|w| manner.split([' ', ',']).any(|p| p.starts_with(w)))
}

/// Swap left <-> right (and leftward(s), leftmost, clockwise...) for mirrored clips,
/// word-boundary aware and case-preserving; idioms like "right away" / "all right" stay.
pub fn mirror_caption(text: &str) -> String {
    const SWAP: &[(&str, &str)] = &[
        ("left", "right"),
        ("right", "left"),
        ("leftward", "rightward"),
        ("rightward", "leftward"),
        ("leftwards", "rightwards"),
        ("rightwards", "leftwards"),
        ("leftmost", "rightmost"),
        ("rightmost", "leftmost"),
        ("clockwise", "counterclockwise"),
        ("counterclockwise", "clockwise"),
        ("anticlockwise", "clockwise"),
    ];
    let mut segs: Vec<(bool, &str)> = Vec::new(); // (is_word, text)
    let mut start = 0;
    let is_w = |c: char| c.is_alphanumeric() || c == '_';
    for (i, c) in text.char_indices() {
        if i > start && is_w(c) != text[start..].starts_with(is_w) {
            segs.push((text[start..i].starts_with(is_w), &text[start..i]));
            start = i;
        }
    }
    if start < text.len() {
        segs.push((text[start..].starts_with(is_w), &text[start..]));
    }
    let words: Vec<usize> = (0..segs.len()).filter(|&i| segs[i].0).collect();
    let mut out = String::with_capacity(text.len() + 8);
    for (i, (is_word, s)) in segs.iter().enumerate() {
        let lower = s.to_lowercase();
        let k = words.iter().position(|&w| w == i);
        let near = |d: isize| {
            k.and_then(|k| words.get((k as isize + d) as usize)).map(|&w| segs[w].1.to_lowercase()).unwrap_or_default()
        };
        let idiom = lower == "right" && (near(-1) == "all" || ["away", "now"].contains(&near(1).as_str()));
        match SWAP.iter().find(|(a, _)| *is_word && !idiom && *a == lower) {
            Some((_, rep)) if s.len() > 1 && s.chars().all(|c| c.is_uppercase()) => out.push_str(&rep.to_uppercase()),
            Some((_, rep)) if s.starts_with(char::is_uppercase) => {
                out.push_str(&rep[..1].to_uppercase());
                out.push_str(&rep[1..]);
            }
            Some((_, rep)) => out.push_str(rep),
            None => out.push_str(s),
        }
    }
    out
}

/// Lowercase words without punctuation; hyphenated words are split, "'s" becomes its own token.
fn words(caption: &str) -> Vec<String> {
    let mut out = Vec::new();
    for raw in caption.to_lowercase().split(|c: char| c.is_whitespace() || c == '-' || c == '/') {
        let w = raw.trim_matches(|c: char| !c.is_alphanumeric() && c != '\'');
        let (w, poss) = match w.strip_suffix("'s") {
            Some(b) => (b, true),
            None => (w, false),
        };
        let w: String = w.chars().filter(|c| c.is_alphanumeric()).collect();
        if !w.is_empty() {
            out.push(w);
        }
        if poss {
            out.push("'s".to_string());
        }
    }
    out
}

/// HumanML3D's token field: `word/TAG` per word. Nothing here reads the part-of-speech
/// tags (the text encoder takes the caption itself), so every word carries `OTHER`, the
/// tag HumanML3D's own loader gives a word it does not know, instead of a guess.
pub fn tokens(caption: &str) -> String {
    words(caption).iter().map(|w| format!("{w}/OTHER")).collect::<Vec<_>>().join(" ")
}

/// One line of a HumanML3D `texts/*.txt` file: `caption#tokens#0.0#0.0` (whole clip).
pub fn humanml3d_line(caption: &str) -> String {
    let c = caption.replace(['#', '\n', '\r'], " ");
    let c = c.trim();
    format!("{c}#{}#0.0#0.0", tokens(c))
}

/// Parse one `caption#tokens#start#end` line (HumanML3D / KIT-ML text files).
pub fn parse_humanml3d_line(line: &str) -> Result<CaptionLine, CaptionError> {
    let f: Vec<&str> = line.trim_end_matches(['\n', '\r']).split('#').collect();
    if f.len() != 4 {
        return Err(CaptionError::Line(format!(
            "expected 4 '#'-separated fields (caption#tokens#start#end), found {}: {line:?}",
            f.len()
        )));
    }
    let num = |s: &str, what: &str| -> Result<f32, CaptionError> {
        s.trim()
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| CaptionError::Line(format!("{what} time {s:?} is not a number: {line:?}")))
    };
    let (start, end) = (num(f[2], "start")?, num(f[3], "end")?);
    if f[0].trim().is_empty() {
        return Err(CaptionError::Line(format!("empty caption: {line:?}")));
    }
    Ok(CaptionLine {
        caption: f[0].trim().to_string(),
        tokens: f[1].split_whitespace().map(String::from).collect(),
        start,
        end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");
    fn labels(ds: &str, file: &str) -> Vec<String> {
        let t = std::fs::read_to_string(format!("{DATA}/bandai-namco/{ds}/{file}")).unwrap();
        t.lines().map(|l| strip_prefix(l.trim()).to_string()).filter(|l| !l.is_empty()).collect()
    }
    /// (description, KIT sentences) of every row of the three CMU `takes.tsv` files.
    fn cmu_rows() -> Vec<(String, Vec<String>)> {
        let mut out = vec![];
        for f in ["cmu/takes.tsv", "cmu/amc/takes.tsv", "cmu/iclone-bvh/takes.tsv"] {
            let t = std::fs::read_to_string(format!("{DATA}/{f}")).unwrap();
            out.extend(t.lines().skip(1).map(|l| {
                let f: Vec<&str> = l.split('\t').collect();
                (
                    f[2].to_string(),
                    f.get(3).map_or(vec![], |s| {
                        s.split(" | ").map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect()
                    }),
                )
            }));
        }
        out
    }
    fn check(caps: &[String], what: &str, min: usize, max: usize) {
        assert!((min..=max).contains(&caps.len()), "{what}: {caps:?}");
        for (i, c) in caps.iter().enumerate() {
            assert!(c.ends_with('.') && !c.contains(['{', '}']) && !c.contains("  "), "{what}: {c}");
            assert!(c.starts_with(|ch: char| ch.is_lowercase()), "{what}: {c}");
            assert!(!caps[..i].contains(c), "{what}: duplicate {c}");
        }
    }

    #[test]
    fn every_bandai_combination() {
        for ds in ["dataset-1", "dataset-2"] {
            for c in labels(ds, "content_label.txt") {
                for s in labels(ds, "style_label.txt") {
                    for seed in 0..20 {
                        let caps = captions_for(&Label::Bandai { content: &c, style: &s }, seed).unwrap();
                        check(&caps, &format!("{c}/{s}"), 4, 6);
                        let lr = |w: &str| caps.iter().all(|x| x.contains(w));
                        if c.contains("left") {
                            assert!(lr("left"), "{caps:?}");
                        }
                        if c.contains("right") {
                            assert!(lr("right"), "{caps:?}");
                        }
                        if s == "normal" {
                            assert!(caps.iter().all(|x| !x.contains("like a")), "{caps:?}");
                        }
                    }
                }
            }
        }
        assert_eq!(
            captions_for(&Label::Bandai { content: "fly", style: "normal" }, 0).unwrap_err(),
            CaptionError::UnknownBandai("fly".into())
        );
        assert!(captions_for(&Label::Bandai { content: "walk", style: "sleepy" }, 0)
            .unwrap_err()
            .to_string()
            .contains("sleepy"));
    }

    #[test]
    fn every_hdm05_class() {
        let t = std::fs::read_to_string(format!("{DATA}/hdm05/clips.tsv")).unwrap();
        let classes: std::collections::BTreeSet<&str> =
            t.lines().skip(1).filter_map(|l| l.split('\t').nth(2)).collect();
        assert_eq!(classes.len(), 11);
        for class in classes {
            for seed in 0..10 {
                let caps = captions_for(&Label::Hdm05 { class }, seed).unwrap();
                check(&caps, class, 4, 6);
                if class.ends_with('R') {
                    assert!(caps.iter().all(|c| c.contains("right")), "{caps:?}");
                }
            }
        }
        assert!(captions_for(&Label::Hdm05 { class: "cartwheel" }, 0).unwrap_err().to_string().contains("cartwheel"));
    }

    #[test]
    fn deterministic_and_varied() {
        let l = Label::Bandai { content: "walk", style: "elderly" };
        assert_eq!(captions_for(&l, 7).unwrap(), captions_for(&l, 7).unwrap());
        let differing = (0..20).filter(|&s| captions_for(&l, s).unwrap() != captions_for(&l, s + 100).unwrap()).count();
        assert!(differing >= 18, "{differing}");
        let all: std::collections::HashSet<String> = (0..50).flat_map(|s| captions_for(&l, s).unwrap()).collect();
        assert!(all.len() > 40 && all.iter().any(|c| c.contains("old man")), "{}", all.len());
        // Every word order of the parts file shows up.
        assert!(all.iter().any(|c| c.contains("is slowly walking") || c.contains("slowly walks")), "{all:?}");
        assert!(
            all.iter().any(|c| c.split(',').next().is_some_and(|w| w.ends_with("ly") && !w.contains(' '))),
            "{all:?}"
        );
    }

    #[test]
    fn mirror() {
        for seed in 0..20 {
            for c in captions_for(&Label::Bandai { content: "wave-left-hand", style: "feminine" }, seed).unwrap() {
                let m = mirror_caption(&c);
                assert!(c.contains("left") && m.contains("right") && !m.contains("left"), "{c} -> {m}");
                assert_eq!(mirror_caption(&m), c);
            }
        }
        assert_eq!(mirror_caption("a person turns left."), "a person turns right.");
        assert_eq!(
            mirror_caption("Left hand, RIGHT foot, leftover rightly left-handed"),
            "Right hand, LEFT foot, leftover rightly right-handed"
        );
        assert_eq!(mirror_caption("he turns right away, all right"), "he turns right away, all right");
        assert_eq!(mirror_caption("turns clockwise"), "turns counterclockwise");
    }

    #[test]
    fn tokens_are_words_without_guessed_tags() {
        assert_eq!(
            tokens("A man kicks, with his left-leg; someone's hand."),
            "a/OTHER man/OTHER kicks/OTHER with/OTHER his/OTHER left/OTHER leg/OTHER someone/OTHER 's/OTHER hand/OTHER"
        );
    }

    #[test]
    fn lines_round_trip_and_errors() {
        for seed in 0..5 {
            for c in captions_for(&Label::Bandai { content: "guide", style: "chimpira" }, seed).unwrap() {
                let l = humanml3d_line(&c);
                let p = parse_humanml3d_line(&l).unwrap();
                assert_eq!(
                    (p.caption.as_str(), p.tokens.join(" "), p.start, p.end),
                    (c.as_str(), tokens(&c), 0.0, 0.0)
                );
            }
        }
        let real =
            parse_humanml3d_line("a man walks forward.#a/DET man/NOUN walk/VERB forward/ADV#1.5#4.25\n").unwrap();
        assert_eq!((real.tokens.len(), real.start, real.end), (4, 1.5, 4.25));
        for bad in
            ["no fields", "a#b#0.0", "a#b#0.0#0.0#x", "a#b#zero#0.0", "a#b#0.0#", "a#b#0.0#nan", "#a/DET#0.0#0.0"]
        {
            assert!(parse_humanml3d_line(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn every_cmu_row() {
        for (desc, kit) in cmu_rows() {
            let caps =
                captions_for(&Label::Cmu { description: &desc, sentences: &kit }, 3).unwrap_or_else(|e| panic!("{e}"));
            check(&caps, &desc, 4.max(kit.len()), 12);
            for k in &kit {
                assert!(caps.contains(&finish(k)), "{k} missing in {caps:?}");
            }
        }
        let kit = vec!["A person takes a step forward and then kicks a ball,".to_string()];
        let caps = captions_for(&Label::Cmu { description: "kick", sentences: &kit }, 1).unwrap();
        assert_eq!(caps[0], "a person takes a step forward and then kicks a ball.");
        let composed = captions_for(&Label::Cmu { description: "walk, jump", sentences: &[] }, 1).unwrap();
        assert!(composed.iter().any(|c| c.contains(" and then ")), "{composed:?}");
        let dance = captions_for(&Label::Cmu { description: "dance - pirouette, turn", sentences: &[] }, 1).unwrap();
        assert!(dance.iter().any(|c| c.contains("ballet")), "{dance:?}");
        assert!(captions_for(&Label::Cmu { description: "cartwheel", sentences: &[] }, 0)
            .unwrap_err()
            .to_string()
            .contains("cartwheel"));
    }

    #[test]
    fn parts_files_are_checked() {
        let base = "subjects = [\"a person\"]\npatterns = [{ text = \"{subject} {action}\" }]\n[hdm05.hop]\nphrases = [\"hops\"]\n";
        let p = CaptionParts::from_toml(base).unwrap();
        assert_eq!(p.captions_for(&Label::Hdm05 { class: "hop" }, 0).unwrap(), ["a person hops."]);
        for (text, want) in [
            (base.replace("{subject} {action}", "{subject} hops"), "no {action}"),
            (base.replace("{subject} {action}", "{who} {action}"), "a slot other than"),
            (base.replace("[\"hops\"]", "[]"), "[hdm05.\"hop\"] has no phrases"),
            (base.replace("phrases", "phrase"), "unknown field"),
            (base.replace("[\"a person\"]", "[\"a person\""), "caption parts: "),
        ] {
            let e = CaptionParts::from_toml(&text).unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} lacks {want:?}");
        }
    }
}
