//! Captions for the dataset builder: HumanML3D-style English sentences built from
//! Bandai Namco content/style labels and CMU descriptions (plus KIT-ML sentences),
//! left/right mirroring, spaCy-style `lemma/POS` tokens and the `texts/*.txt` line format.
//!
//! Meanings of the less obvious Bandai contents, checked by forward kinematics of the
//! clips: `bye` raises the right hand and waves; `byebye` waves both hands; `guide`
//! extends the right hand forward (showing the way); `respond` raises the left hand high;
//! `call` leans forward, calls out, then waves someone over; `kick` kicks with the right
//! leg; `slash` lifts both hands and swings down (sword); dataset-1 `walk-left/right` are
//! diagonal paths forward-left/right, not turns.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use std::collections::HashMap;
use std::sync::OnceLock;

/// The labels of one clip (Bandai content without the `dataset-N_` prefix).
pub enum Label<'a> {
    Bandai { content: &'a str, style: &'a str },
    Cmu { description: &'a str, sentences: &'a [String] },
}

/// One parsed line of a HumanML3D `texts/*.txt` file.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptionLine {
    pub caption: String,
    pub tokens: Vec<String>,
    pub start: f32,
    pub end: f32,
}

/// Verb phrases (third person singular, `{p}` = possessive pronoun of the subject).
struct Content { key: &'static str, loco: bool, vps: &'static [&'static str], neutral: &'static [&'static str] }
/// `subjects`: styled noun phrases; `adverbs`: manner phrases after the verb phrase
/// (a leading ',' attaches without a space); `loco`: extra manner phrases for locomotion.
struct Style { keys: &'static [&'static str], subjects: &'static [&'static str], adverbs: &'static [&'static str], loco: &'static [&'static str] }

const SUBJECTS: &[&str] = &["a person", "a person", "someone", "the person", "a figure", "a human", "somebody"];
const WALK: &[&str] = &["walks forward", "is walking forward", "walks straight ahead", "walks forward in a straight line", "takes a walk forward", "walks ahead"];
const RUN: &[&str] = &["runs forward", "is running forward", "runs straight ahead", "jogs forward", "runs forward in a straight line"];
const PACE: &[&str] = &["at a normal pace", "at a steady pace", "casually"];

static CONTENTS: &[Content] = &[
    Content { key: "walk", loco: true, vps: WALK, neutral: PACE },
    Content { key: "run", loco: true, vps: RUN, neutral: &["at a steady pace", "at a moderate speed"] },
    Content { key: "dash", loco: true, vps: &["dashes forward", "sprints forward", "runs forward very fast", "sprints ahead", "is sprinting forward", "dashes ahead"], neutral: &["at full speed", "as fast as possible", "quickly"] },
    Content { key: "walk-back", loco: true, vps: &["walks backwards", "walks backward", "is walking backwards", "steps backwards", "moves backwards without turning around", "walks back without turning around"], neutral: &["at a steady pace"] },
    Content { key: "walk-left", loco: true, vps: &["walks diagonally forward to the left", "walks forward and to the left", "walks diagonally to the left", "walks forward at an angle to the left", "is walking diagonally forward to the left"], neutral: PACE },
    Content { key: "walk-right", loco: true, vps: &["walks diagonally forward to the right", "walks forward and to the right", "walks diagonally to the right", "walks forward at an angle to the right", "is walking diagonally forward to the right"], neutral: PACE },
    Content { key: "bow", loco: false, vps: &["bows", "bows forward", "takes a bow", "bows to someone", "bends forward into a bow", "bows at the waist"], neutral: &["politely", "respectfully"] },
    Content { key: "bye", loco: false, vps: &["waves goodbye", "waves a hand to say goodbye", "raises a hand and waves goodbye", "says goodbye with a wave", "waves goodbye to someone"], neutral: &["casually"] },
    Content { key: "byebye", loco: false, vps: &["waves goodbye with both hands", "waves both hands to say goodbye", "raises both hands and waves goodbye", "says goodbye, waving both hands", "is waving both hands in farewell"], neutral: &[] },
    Content { key: "guide", loco: false, vps: &["gestures forward with {p} right hand as if showing the way", "points the way forward with {p} right hand", "extends {p} right arm to show someone the way", "guides someone with a sweep of the right hand", "holds out the right hand to guide someone forward"], neutral: &["politely"] },
    Content { key: "respond", loco: false, vps: &["raises {p} left hand high", "raises the left hand as if answering", "puts {p} left hand up to respond", "lifts {p} left arm up high in response", "raises {p} left hand above {p} head"], neutral: &[] },
    Content { key: "call", loco: false, vps: &["leans forward and calls out to someone", "calls out to someone in the distance", "calls someone over", "leans forward to call out, then waves someone over", "calls out and beckons someone with {p} hands"], neutral: &["loudly"] },
    Content { key: "punch", loco: false, vps: &["punches forward", "throws a punch", "punches straight ahead", "steps forward and throws a punch", "throws a punch forward"], neutral: &["quickly"] },
    Content { key: "kick", loco: false, vps: &["kicks forward with {p} right leg", "kicks high with the right leg", "does a front kick with {p} right leg", "kicks the right foot forward", "lifts {p} right leg and kicks"], neutral: &[] },
    Content { key: "slash", loco: false, vps: &["slashes downward with both hands as if holding a sword", "swings an imaginary sword down", "raises both arms and slashes down", "makes a sword slash with both hands", "swings a sword with both hands"], neutral: &[] },
    Content { key: "dance-short", loco: false, vps: &["dances", "does a short dance", "dances in place", "performs a short dance", "dances to music"], neutral: &["rhythmically"] },
    Content { key: "dance-long", loco: false, vps: &["dances", "does a long dance", "dances in place", "performs a long dance", "dances to music"], neutral: &["rhythmically"] },
    Content { key: "walk-turn-left", loco: true, vps: &["walks forward and turns left", "walks and turns to the left", "walks forward, then turns left", "makes a left turn while walking", "walks ahead and turns left"], neutral: PACE },
    Content { key: "walk-turn-right", loco: true, vps: &["walks forward and turns right", "walks and turns to the right", "walks forward, then turns right", "makes a right turn while walking", "walks ahead and turns right"], neutral: PACE },
    Content { key: "wave-both-hands", loco: false, vps: &["waves both hands", "waves with both hands", "raises both hands and waves", "is waving both hands", "waves both of {p} hands back and forth"], neutral: &[] },
    Content { key: "wave-left-hand", loco: false, vps: &["waves {p} left hand", "waves with {p} left hand", "raises {p} left hand and waves", "is waving {p} left hand", "waves the left hand back and forth", "gives a wave with the left hand"], neutral: &[] },
    Content { key: "wave-right-hand", loco: false, vps: &["waves {p} right hand", "waves with {p} right hand", "raises {p} right hand and waves", "is waving {p} right hand", "waves the right hand back and forth", "gives a wave with the right hand"], neutral: &[] },
    Content { key: "raise-up-both-hands", loco: false, vps: &["raises both hands", "raises both hands up", "lifts both arms up", "puts both hands up in the air", "raises both arms above {p} head", "is raising both hands"], neutral: &[] },
    Content { key: "raise-up-left-hand", loco: false, vps: &["raises {p} left hand", "lifts {p} left arm up", "puts {p} left hand up", "raises the left hand up in the air", "is raising {p} left hand"], neutral: &[] },
    Content { key: "raise-up-right-hand", loco: false, vps: &["raises {p} right hand", "lifts {p} right arm up", "puts {p} right hand up", "raises the right hand up in the air", "is raising {p} right hand"], neutral: &[] },
];

/// CMU descriptions (as in `takes.tsv`); compound ones not listed are built from their parts.
static CMU: &[Content] = &[
    Content { key: "walk", loco: true, vps: WALK, neutral: PACE },
    Content { key: "run", loco: true, vps: RUN, neutral: &["at a steady pace"] },
    Content { key: "run/jog", loco: true, vps: &["runs forward", "jogs forward", "is jogging forward", "runs at a jogging pace", "jogs ahead"], neutral: &["at a steady pace"] },
    Content { key: "slow walk", loco: true, vps: &["walks forward slowly", "walks slowly", "is slowly walking forward", "takes a slow walk forward", "walks ahead at a slow pace"], neutral: &[] },
    Content { key: "brisk walk", loco: true, vps: &["walks briskly forward", "walks forward quickly", "is walking at a brisk pace", "walks ahead briskly", "hurries forward at a brisk walk"], neutral: &[] },
    Content { key: "walk/stride", loco: true, vps: &["strides forward", "walks forward with long strides", "takes long strides forward", "is striding ahead"], neutral: &[] },
    Content { key: "slow walk/stride", loco: true, vps: &["walks slowly with long strides", "strides forward slowly", "takes slow, long strides forward", "is slowly striding forward"], neutral: &[] },
    Content { key: "walk, exaggerated stride", loco: true, vps: &["walks forward with exaggerated strides", "takes big, exaggerated steps forward", "walks with very long strides", "strides forward with exaggerated steps"], neutral: &[] },
    Content { key: "walk on uneven terrain", loco: true, vps: &["walks over uneven ground", "walks carefully across uneven terrain", "walks forward on uneven ground", "steps carefully over bumpy ground", "makes {p} way across uneven terrain"], neutral: &[] },
    Content { key: "jump", loco: false, vps: &["jumps", "jumps up", "does a jump", "jumps into the air", "makes a jump"], neutral: &[] },
    Content { key: "balance", loco: false, vps: &["keeps {p} balance", "balances", "steadies {p} balance"], neutral: &[] },
    Content { key: "jump, balance", loco: false, vps: &["jumps and then keeps {p} balance", "jumps and balances after landing", "jumps, then catches {p} balance", "makes a jump and steadies {p} balance"], neutral: &[] },
    Content { key: "forward jump", loco: false, vps: &["jumps forward", "does a forward jump", "jumps forward with both feet", "leaps forward", "makes a jump forward"], neutral: &[] },
    Content { key: "run jump", loco: true, vps: &["runs up and jumps forward", "takes a run and jumps forward", "jumps forward after a short run", "runs and leaps forward with both feet"], neutral: &[] },
    Content { key: "jump up to grab", loco: false, vps: &["jumps up to grab something", "jumps up and grabs something above", "jumps to grab something overhead"], neutral: &[] },
    Content { key: "reach for", loco: false, vps: &["reaches up for something", "reaches for something overhead"], neutral: &[] },
    Content { key: "tiptoe", loco: false, vps: &["stands on tiptoe", "rises on tiptoe"], neutral: &[] },
    Content { key: "jump up to grab, reach for, tiptoe", loco: false, vps: &["jumps up to grab something", "reaches up for something overhead", "stands on tiptoe and reaches up", "jumps up and reaches for something above", "stretches up on tiptoe to reach something"], neutral: &[] },
    Content { key: "high sit", loco: false, vps: &["sits down on a high seat and stands back up", "sits down on a tall chair and gets up again", "takes a seat on a high chair, then stands up", "sits on a tall chair and then stands"], neutral: &[] },
    Content { key: "medium sit", loco: false, vps: &["sits down on a chair and stands back up", "sits down on a chair, then gets up", "takes a seat and then stands up again", "sits on a chair and rises again"], neutral: &[] },
    Content { key: "kick", loco: false, vps: &["steps forward and kicks", "kicks a ball", "takes a step and kicks forward", "kicks forward", "steps up and kicks a ball"], neutral: &[] },
];

const NO_STYLE: Style = Style { keys: &["normal"], subjects: &[], adverbs: &[], loco: &[] };
static STYLES: &[Style] = &[
    NO_STYLE,
    Style { keys: &["happy"], subjects: &["a happy person", "a cheerful person", "a joyful person"], adverbs: &["happily", "cheerfully", "joyfully", ", looking happy", "in a cheerful mood"], loco: &["with a bounce in {p} step"] },
    Style { keys: &["sad"], subjects: &["a sad person", "a gloomy person", "an unhappy person"], adverbs: &["sadly", "dejectedly", ", looking sad", "in a gloomy way", "with drooping shoulders"], loco: &["with slow, dragging steps"] },
    Style { keys: &["angry"], subjects: &["an angry person", "a furious person", "an irritated person"], adverbs: &["angrily", "furiously", "aggressively", ", looking angry", "in an angry manner"], loco: &["with stomping steps"] },
    Style { keys: &["proud"], subjects: &["a proud person", "a confident person", "a proud figure"], adverbs: &["proudly", "confidently", "with {p} chest out", "in a proud manner", "with {p} head held high"], loco: &["with a proud stride"] },
    Style { keys: &["not-confident"], subjects: &["a timid person", "a shy person", "an insecure person", "a hesitant person"], adverbs: &["timidly", "shyly", "hesitantly", "nervously", "without confidence", "in an unsure way"], loco: &["with small, hesitant steps"] },
    Style { keys: &["masculinity", "masculine"], subjects: &["a man", "the man", "a masculine person", "a manly man", "a strong man"], adverbs: &["in a masculine way", "in a manly manner", "boldly", "with broad, strong movements", "like a tough guy"], loco: &["with wide, heavy strides"] },
    Style { keys: &["feminine"], subjects: &["a woman", "the woman", "an elegant woman", "a graceful woman", "a feminine person", "a lady"], adverbs: &["in a feminine way", "gracefully", "elegantly", "daintily", "in a graceful, feminine manner"], loco: &["with small, graceful steps"] },
    Style { keys: &["childish"], subjects: &["a childlike person", "a playful person", "a person acting like a child"], adverbs: &["like a child", "childishly", "playfully", "in a childish way", "like a little kid"], loco: &["with bouncy, childlike steps"] },
    Style { keys: &["old", "elderly"], subjects: &["an elderly person", "an old person", "an old man", "an elderly man"], adverbs: &["slowly", "stiffly", "feebly", "like an old person", "in an elderly way", "with a slight stoop"], loco: &["with slow, shuffling steps", "with short, careful steps"] },
    Style { keys: &["tired", "exhausted"], subjects: &["a tired person", "an exhausted person", "a weary person"], adverbs: &["wearily", "tiredly", "sluggishly", ", looking tired", "with drooping shoulders", "as if exhausted"], loco: &["with heavy, dragging steps"] },
    Style { keys: &["active"], subjects: &["an energetic person", "an active person", "a lively person"], adverbs: &["energetically", "actively", "vigorously", "with a lot of energy"], loco: &["with big, energetic steps", "with a spring in {p} step"] },
    Style { keys: &["musical"], subjects: &["a theatrical person", "a person acting in a musical", "a musical performer"], adverbs: &["theatrically, like in a musical", "theatrically", "dramatically", "like a musical actor", "with big, theatrical gestures", "as if on stage in a musical"], loco: &["with exaggerated, theatrical steps"] },
    Style { keys: &["giant"], subjects: &["a giant", "a huge, heavy person", "a person pretending to be a giant"], adverbs: &["like a giant", "heavily", "with big, lumbering movements", "in a heavy, giant way"], loco: &["like a giant with heavy steps", "with huge, lumbering steps"] },
    Style { keys: &["chimpira"], subjects: &["a thug", "a swaggering thug", "a delinquent", "a street punk"], adverbs: &["like a thug", "with a swagger", "in an intimidating way", "like a street thug", "menacingly", ", swaggering like a thug"], loco: &["with a swaggering gait"] },
    Style { keys: &["youthful"], subjects: &["a young person", "a youthful person", "a youngster"], adverbs: &["youthfully", "in a youthful way", "with youthful energy", "lightly"], loco: &["with light, springy steps"] },
];

/// Every Bandai content label (without the `dataset-N_` prefix) that has captions.
pub fn known_contents() -> Vec<&'static str> { CONTENTS.iter().map(|c| c.key).collect() }
/// Every Bandai style label that has captions.
pub fn known_styles() -> Vec<&'static str> { STYLES.iter().flat_map(|s| s.keys.iter().copied()).collect() }
/// CMU descriptions with their own entry (others are composed from comma-separated parts).
pub fn known_cmu_descriptions() -> Vec<&'static str> { CMU.iter().map(|c| c.key).collect() }

fn strip_prefix(s: &str) -> &str { s.strip_prefix("dataset-1_").or_else(|| s.strip_prefix("dataset-2_")).unwrap_or(s) }
fn pick<'a>(rng: &mut ChaCha8Rng, s: &[&'a str]) -> &'a str { s[rng.random_range(0..s.len())] }

fn possessive(subject: &str) -> &'static str {
    let has = |ws: &[&str]| subject.split(' ').any(|w| ws.contains(&w));
    if has(&["woman", "lady", "girl"]) { "her" } else if has(&["man", "guy", "boy"]) { "his" } else { "their" }
}

/// Lowercase first letter, single spaces, final period.
fn finish(s: &str) -> String {
    let mut t = s.split_whitespace().collect::<Vec<_>>().join(" ").replace(" ,", ",");
    while t.ends_with(['.', ',', ';', ':', ' ']) { t.pop(); }
    let mut c = t.chars();
    let first = c.next().map(|f| f.to_lowercase().collect::<String>()).unwrap_or_default();
    format!("{first}{}.", c.as_str())
}

fn sentence(subject: &str, pre: &str, vp: &str, post: &str) -> String {
    let vp = match (pre, vp.strip_prefix("is ")) {
        ("", _) => vp.to_string(),
        (p, Some(rest)) => format!("is {p} {rest}"),
        (p, None) => format!("{p} {vp}"),
    };
    let post = if post.is_empty() || post.starts_with(',') { post.to_string() } else { format!(" {post}") };
    format!("{subject} {vp}{post}").replace("{p}", possessive(subject))
}

/// Skip "a sad person walks sadly": a subject word that starts a word of the manner phrase.
fn redundant(subject: &str, post: &str) -> bool {
    subject.split(' ').filter(|w| w.len() >= 3 && !["the", "person", "man", "woman"].contains(w)).any(|w| post.split([' ', ',']).any(|p| p.starts_with(w)))
}

fn build(rng: &mut ChaCha8Rng, vps: &[&str], neutral: &[&str], loco: bool, st: &Style) -> Vec<String> {
    let styled = !st.adverbs.is_empty();
    let mut post: Vec<&str> = if styled { st.adverbs.to_vec() } else { neutral.to_vec() };
    if styled && loco { post.extend_from_slice(st.loco); }
    let pre: Vec<&str> = post.iter().copied().filter(|a| a.ends_with("ly") && !a.contains([' ', ','])).collect();
    let subjects: &[&str] = if st.subjects.is_empty() { SUBJECTS } else { st.subjects };
    let n = rng.random_range(4..=6usize);
    let (mut out, mut plain_used) = (Vec::<String>::new(), !styled);
    for _ in 0..500 {
        if out.len() >= n { break; }
        let (subj, styled_subj, vp) = (pick(rng, SUBJECTS), pick(rng, subjects), pick(rng, vps));
        let pst = if post.is_empty() { "" } else { pick(rng, &post) };
        let pr = if pre.is_empty() { "" } else { pick(rng, &pre) };
        let s = match rng.random_range(0..8u32) {
            0 | 1 => sentence(subj, "", vp, pst),
            2 => sentence(subj, pr, vp, ""),
            3 | 4 => sentence(styled_subj, "", vp, ""),
            5 if !redundant(styled_subj, pst) => sentence(styled_subj, "", vp, pst),
            6 if !pr.is_empty() => format!("{pr}, {}", sentence(subj, "", vp, "")),
            7 if !plain_used => { plain_used = true; sentence(subj, "", vp, "") }
            _ => continue,
        };
        let s = finish(&s);
        if !out.contains(&s) { out.push(s); }
    }
    for vp in vps { for subj in subjects { // unreachable in practice: enough combinations
        let s = finish(&sentence(subj, "", vp, ""));
        if out.len() < 4 && !out.contains(&s) { out.push(s); }
    } }
    out
}

fn cmu_vps(description: &str) -> Result<(Vec<String>, &'static [&'static str], bool), String> {
    let d = description.trim().to_lowercase();
    if let Some(c) = CMU.iter().find(|c| c.key == d) { return Ok((c.vps.iter().map(|s| s.to_string()).collect(), c.neutral, c.loco)); }
    let parts: Vec<&Content> = d.split(',').map(|p| CMU.iter().find(|c| c.key == p.trim())).collect::<Option<_>>()
        .ok_or_else(|| format!("unknown CMU description '{description}'"))?;
    let first = parts.first().ok_or_else(|| format!("unknown CMU description '{description}'"))?;
    let vps = first.vps.iter().enumerate()
        .map(|(i, vp)| std::iter::once(vp.to_string()).chain(parts[1..].iter().map(|c| c.vps[i % c.vps.len()].to_string())).collect::<Vec<_>>().join(" and then "))
        .collect();
    Ok((vps, first.neutral, first.loco))
}

/// 4 to 6 distinct captions for one clip (CMU: the cleaned KIT sentences plus generated
/// ones, at least 4), deterministic for a given seed. Err names an unknown label.
pub fn captions_for(label: &Label, seed: u64) -> Result<Vec<String>, String> {
    // Mix the label into the seed (FNV-1a) so one seed does not give every label the same sentence shapes.
    let key = match label { Label::Bandai { content, style } => format!("{content}/{style}"), Label::Cmu { description, .. } => description.to_string() };
    let mixed = key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ mixed);
    match label {
        Label::Bandai { content, style } => {
            let (c, s) = (strip_prefix(content), strip_prefix(style));
            let c = CONTENTS.iter().find(|x| x.key == c).ok_or_else(|| format!("unknown Bandai content label '{content}'"))?;
            let st = STYLES.iter().find(|x| x.keys.contains(&s)).ok_or_else(|| format!("unknown Bandai style '{style}'"))?;
            Ok(build(&mut rng, c.vps, c.neutral, c.loco, st))
        }
        Label::Cmu { description, sentences } => {
            let (vps, neutral, loco) = cmu_vps(description)?;
            let refs: Vec<&str> = vps.iter().map(|s| s.as_str()).collect();
            let generated = build(&mut rng, &refs, neutral, loco, &NO_STYLE);
            let mut out: Vec<String> = Vec::new();
            for s in sentences.iter().filter(|s| !s.trim().is_empty()).map(|s| finish(s.trim())) {
                if !out.contains(&s) { out.push(s); }
            }
            let target = generated.len().max(out.len() + 2);
            for g in generated { if out.len() < target && !out.contains(&g) { out.push(g); } }
            Ok(out)
        }
    }
}

/// Swap left <-> right (and leftward(s), leftmost, clockwise...) for mirrored clips,
/// word-boundary aware and case-preserving; idioms like "right away" / "all right" stay.
pub fn mirror_caption(text: &str) -> String {
    const SWAP: &[(&str, &str)] = &[("left", "right"), ("right", "left"), ("leftward", "rightward"), ("rightward", "leftward"), ("leftwards", "rightwards"), ("rightwards", "leftwards"),
        ("leftmost", "rightmost"), ("rightmost", "leftmost"), ("clockwise", "counterclockwise"), ("counterclockwise", "clockwise"), ("anticlockwise", "clockwise")];
    let mut segs: Vec<(bool, &str)> = Vec::new(); // (is_word, text)
    let mut start = 0;
    let is_w = |c: char| c.is_alphanumeric() || c == '_';
    for (i, c) in text.char_indices() {
        if i > start && is_w(c) != text[start..].starts_with(is_w) { segs.push((text[start..i].starts_with(is_w), &text[start..i])); start = i; }
    }
    if start < text.len() { segs.push((text[start..].starts_with(is_w), &text[start..])); }
    let words: Vec<usize> = (0..segs.len()).filter(|&i| segs[i].0).collect();
    let mut out = String::with_capacity(text.len() + 8);
    for (i, (is_word, s)) in segs.iter().enumerate() {
        let lower = s.to_lowercase();
        let k = words.iter().position(|&w| w == i);
        let near = |d: isize| k.and_then(|k| words.get((k as isize + d) as usize)).map(|&w| segs[w].1.to_lowercase()).unwrap_or_default();
        let idiom = lower == "right" && (near(-1) == "all" || ["away", "now"].contains(&near(1).as_str()));
        match SWAP.iter().find(|(a, _)| *is_word && !idiom && *a == lower) {
            Some((_, rep)) if s.len() > 1 && s.chars().all(|c| c.is_uppercase()) => out.push_str(&rep.to_uppercase()),
            Some((_, rep)) if s.starts_with(char::is_uppercase) => { out.push_str(&rep[..1].to_uppercase()); out.push_str(&rep[1..]); }
            Some((_, rep)) => out.push_str(rep),
            None => out.push_str(s),
        }
    }
    out
}

// ---- POS tagging: a small lexicon for the words of the templates and the KIT sentences ----
const LEXICON: &[(&str, &str)] = &[
    ("DET", "a an the this that these those his her their its both each every some another all any no"),
    ("PRON", "someone somebody something anyone everyone it they them him himself herself themselves he she"),
    ("ADP", "with like in on at to of from into onto over across around behind after before toward towards above through along up down out off about by near without under for beside"),
    ("CCONJ", "and or but"), ("SCONJ", "while as if than because though"), ("PART", "to not"), ("NUM", "one two three four five"),
    ("ADV", "downward forth forward forwards backward backwards back ahead straight then again also very too away diagonally overhead high fast low left right loudly quickly slowly"),
    ("ADJ", "left right straight high fast low forward happy sad angry proud confident timid shy insecure hesitant nervous unsure masculine manly strong broad feminine graceful elegant \
        childlike playful childish little young youthful old elderly tired exhausted weary active energetic lively theatrical dramatic musical giant huge heavy big large long short \
        small quick slow brisk uneven bumpy tall medium polite slight casual cheerful joyful gloomy unhappy furious irritated aggressive bold tough wide light springy bouncy careful \
        full possible normal steady moderate exaggerated intimidating imaginary distant stiff front"),
    ("NOUN", "person man woman human figure child kid thug giant punk delinquent youngster performer actor lady guy hand arm leg foot head chest shoulder waist body step stride pace \
        way path direction side line ground terrain chair seat ball sword air place spot dance bow wave goodbye musical stage manner mood energy swagger gait bounce spring speed run \
        jog walk kick punch jump balance turn angle left right distance front tiptoe farewell gesture movement sweep response slash music stoop lot confidence street"),
    ("VERB", "walk run dash sprint jog step move bow bend take do make wave say raise lift put hold gesture point extend guide show call lean beckon punch throw kick slash swing dance \
        perform turn stride hurry jump leap reach grab stand stretch sit get rise balance keep catch steady land look act pretend stomp drag droop shuffle swagger lumber answer respond \
        give stop go come steady"),
];
const IRREGULAR: &str = "is:be:AUX are:be:AUX was:be:AUX were:be:AUX be:be:AUX been:be:AUX being:be:AUX ran:run:VERB took:take:VERB stood:stand:VERB sat:sit:VERB held:hold:VERB \
    threw:throw:VERB got:get:VERB made:make:VERB went:go:VERB gave:give:VERB said:say:VERB rose:rise:VERB leapt:leap:VERB caught:catch:VERB kept:keep:VERB bent:bend:VERB \
    swung:swing:VERB strode:stride:VERB does:do:VERB did:do:VERB feet:foot:NOUN men:man:NOUN women:woman:NOUN children:child:NOUN people:person:NOUN";

fn lexicon() -> &'static HashMap<&'static str, Vec<&'static str>> {
    static LEX: OnceLock<HashMap<&'static str, Vec<&'static str>>> = OnceLock::new();
    LEX.get_or_init(|| {
        let mut m: HashMap<&str, Vec<&str>> = HashMap::new();
        for (tag, words) in LEXICON { for w in words.split_whitespace() { m.entry(w).or_default().push(tag); } }
        m
    })
}

/// (lemma, candidate tags) from the lexicon with regular inflections, None if unknown.
fn analyse(w: &str) -> Option<(String, Vec<&'static str>)> {
    let lex = lexicon();
    if let Some(e) = IRREGULAR.split_whitespace().map(|e| e.split(':').collect::<Vec<_>>()).find(|e| e[0] == w) {
        return Some((e[1].to_string(), vec![if e[2] == "AUX" { "AUX" } else if e[2] == "NOUN" { "NOUN" } else { "VERB" }]));
    }
    if let Some(t) = lex.get(w) { return Some((w.to_string(), t.clone())); }
    let with = |stem: String, allowed: &[&'static str]| -> Option<(String, Vec<&'static str>)> {
        let t: Vec<&str> = lex.get(stem.as_str())?.iter().copied().filter(|t| allowed.contains(t)).collect();
        (!t.is_empty()).then_some((stem, t))
    };
    let dedouble = |s: &str| { let b = s.as_bytes(); (b.len() > 2 && b[b.len() - 1] == b[b.len() - 2]).then(|| s[..s.len() - 1].to_string()) };
    if let Some(s) = w.strip_suffix("ies") { if let Some(r) = with(format!("{s}y"), &["NOUN", "VERB"]) { return Some(r); } }
    if let Some(s) = w.strip_suffix('s') {
        if let Some(r) = with(s.to_string(), &["NOUN", "VERB"]).or_else(|| with(s.strip_suffix('e')?.to_string(), &["NOUN", "VERB"])) { return Some(r); }
    }
    for suf in ["ing", "ed"] {
        if let Some(s) = w.strip_suffix(suf) {
            let cands = [Some(s.to_string()), Some(format!("{s}e")), dedouble(s), s.strip_suffix('i').map(|x| format!("{x}y"))];
            if let Some(r) = cands.into_iter().flatten().find_map(|c| with(c, &["VERB"])) { return Some(r); }
        }
    }
    None
}

/// Lowercase words without punctuation; hyphenated words are split, "'s" becomes its own token.
fn words(caption: &str) -> Vec<String> {
    let mut out = Vec::new();
    for raw in caption.to_lowercase().split(|c: char| c.is_whitespace() || c == '-' || c == '/') {
        let w = raw.trim_matches(|c: char| !c.is_alphanumeric() && c != '\'');
        let (w, poss) = match w.strip_suffix("'s") { Some(b) => (b, true), None => (w, false) };
        let w: String = w.chars().filter(|c| c.is_alphanumeric()).collect();
        if !w.is_empty() { out.push(w); }
        if poss { out.push("'s".to_string()); }
    }
    out
}

/// HumanML3D token list: `lemma/POS` separated by spaces (spaCy-style universal tags).
pub fn pos_tokens(caption: &str) -> String {
    let ws = words(caption);
    let an: Vec<Option<(String, Vec<&'static str>)>> = ws.iter().map(|w| if w == "'s" { Some((w.clone(), vec!["PART"])) } else { analyse(w) }).collect();
    let mut tags: Vec<&'static str> = Vec::new();
    let mut out = Vec::new();
    for (i, w) in ws.iter().enumerate() {
        let prev = tags.last().copied();
        let next_noun = an.get(i + 1).and_then(|a| a.as_ref()).is_some_and(|(_, t)| t.contains(&"NOUN"));
        let next_base_verb = ws.get(i + 1).and_then(|n| lexicon().get(n.as_str())).is_some_and(|t| t.contains(&"VERB"));
        let (lemma, tag) = match &an[i] {
            Some((l, t)) if t.len() == 1 => (l.clone(), t[0]),
            Some((l, t)) => {
                let has = |x: &str| t.contains(&x);
                let nominal = matches!(prev, Some("DET" | "ADJ" | "NUM")) || (prev == Some("VERB") && ws[i - 1].ends_with("ing"));
                let tag = if has("PART") && has("ADP") { if next_base_verb { "PART" } else { "ADP" } }
                    else if has("ADJ") && next_noun { "ADJ" }
                    else if has("NOUN") && has("VERB") { if nominal { "NOUN" } else { "VERB" } }
                    else if has("NOUN") && (prev == Some("DET") || !has("ADV")) { "NOUN" }
                    else if has("ADV") { "ADV" } else { t[0] };
                (l.clone(), tag)
            }
            None if w.ends_with("ly") => (w.clone(), "ADV"),
            None if w.chars().all(|c| c.is_ascii_digit()) => (w.clone(), "NUM"),
            None if w.len() > 4 && w.ends_with("ing") => (w[..w.len() - 3].to_string(), "VERB"),
            None if w.len() > 3 && w.ends_with("ed") => (w[..w.len() - 2].to_string(), "VERB"),
            None if w.len() > 3 && w.ends_with('s') && !w.ends_with("ss") && matches!(prev, Some("NOUN" | "PRON")) => (w[..w.len() - 1].to_string(), "VERB"),
            None if w.len() > 3 && w.ends_with('s') && !w.ends_with("ss") && !w.ends_with("us") => (w[..w.len() - 1].to_string(), "NOUN"),
            None => (w.clone(), "NOUN"),
        };
        tags.push(tag);
        out.push(format!("{lemma}/{tag}"));
    }
    out.join(" ")
}

/// One line of a HumanML3D `texts/*.txt` file: `caption#tokens#0.0#0.0` (whole clip).
pub fn humanml3d_line(caption: &str) -> String {
    let c = caption.replace(['#', '\n', '\r'], " ");
    let c = c.trim();
    format!("{c}#{}#0.0#0.0", pos_tokens(c))
}

/// Parse one `caption#tokens#start#end` line (HumanML3D / KIT-ML text files).
pub fn parse_humanml3d_line(line: &str) -> Result<CaptionLine, String> {
    let f: Vec<&str> = line.trim_end_matches(['\n', '\r']).split('#').collect();
    if f.len() != 4 { return Err(format!("expected 4 '#'-separated fields (caption#tokens#start#end), found {}: {line:?}", f.len())); }
    let num = |s: &str, what: &str| -> Result<f32, String> {
        s.trim().parse::<f32>().ok().filter(|v| v.is_finite()).ok_or_else(|| format!("{what} time {s:?} is not a number: {line:?}"))
    };
    let (start, end) = (num(f[2], "start")?, num(f[3], "end")?);
    if f[0].trim().is_empty() { return Err(format!("empty caption: {line:?}")); }
    Ok(CaptionLine { caption: f[0].trim().to_string(), tokens: f[1].split_whitespace().map(String::from).collect(), start, end })
}

#[cfg(test)]
mod tests {
    use super::*;
    const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");
    fn labels(ds: &str, file: &str) -> Vec<String> {
        let t = std::fs::read_to_string(format!("{DATA}/bandai-namco/{ds}/{file}")).unwrap();
        t.lines().map(|l| strip_prefix(l.trim()).to_string()).filter(|l| !l.is_empty()).collect()
    }
    fn cmu_rows() -> Vec<(String, Vec<String>)> {
        let t = std::fs::read_to_string(format!("{DATA}/cmu/takes.tsv")).unwrap();
        t.lines().skip(1).map(|l| { let f: Vec<&str> = l.split('\t').collect();
            (f[2].to_string(), f.get(3).map_or(vec![], |s| s.split(" | ").map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect())) }).collect()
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
            for c in labels(ds, "content_label.txt") { for s in labels(ds, "style_label.txt") { for seed in 0..20 {
                let caps = captions_for(&Label::Bandai { content: &c, style: &s }, seed).unwrap();
                check(&caps, &format!("{c}/{s}"), 4, 6);
                let lr = |w: &str| caps.iter().all(|x| x.contains(w));
                if c.contains("left") { assert!(lr("left"), "{caps:?}"); }
                if c.contains("right") { assert!(lr("right"), "{caps:?}"); }
                if s == "normal" { assert!(caps.iter().all(|x| !x.contains("like a")), "{caps:?}"); }
            } } }
        }
        assert!(captions_for(&Label::Bandai { content: "fly", style: "normal" }, 0).unwrap_err().contains("fly"));
        assert!(captions_for(&Label::Bandai { content: "walk", style: "sleepy" }, 0).unwrap_err().contains("sleepy"));
    }

    #[test]
    fn deterministic_and_varied() {
        let l = Label::Bandai { content: "walk", style: "elderly" };
        assert_eq!(captions_for(&l, 7).unwrap(), captions_for(&l, 7).unwrap());
        let differing = (0..20).filter(|&s| captions_for(&l, s).unwrap() != captions_for(&l, s + 100).unwrap()).count();
        assert!(differing >= 18, "{differing}");
        let all: std::collections::HashSet<String> = (0..50).flat_map(|s| captions_for(&l, s).unwrap()).collect();
        assert!(all.len() > 40 && all.iter().any(|c| c.contains("old man")), "{}", all.len());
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
        assert_eq!(mirror_caption("Left hand, RIGHT foot, leftover rightly left-handed"), "Right hand, LEFT foot, leftover rightly right-handed");
        assert_eq!(mirror_caption("he turns right away, all right"), "he turns right away, all right");
        assert_eq!(mirror_caption("turns clockwise"), "turns counterclockwise");
    }

    #[test]
    fn pos_examples() {
        assert_eq!(pos_tokens("a man kicks something with his left leg."), "a/DET man/NOUN kick/VERB something/PRON with/ADP his/DET left/ADJ leg/NOUN");
        assert_eq!(pos_tokens("A person is walking forward, then turns left."), "a/DET person/NOUN be/AUX walk/VERB forward/ADV then/ADV turn/VERB left/ADV");
        assert_eq!(pos_tokens("someone walks with large steps to the right."), "someone/PRON walk/VERB with/ADP large/ADJ step/NOUN to/ADP the/DET right/NOUN");
        assert_eq!(pos_tokens("a person sits down and stood up"), "a/DET person/NOUN sit/VERB down/ADP and/CCONJ stand/VERB up/ADP");
        assert_eq!(pos_tokens("a person waves to say goodbye wearily"), "a/DET person/NOUN wave/VERB to/PART say/VERB goodbye/NOUN wearily/ADV");
        assert_eq!(pos_tokens("a zorb zorbs"), "a/DET zorb/NOUN zorb/VERB");
    }

    #[test]
    fn lexicon_covers_templates_and_kit() {
        let mut texts: Vec<String> = SUBJECTS.iter().map(|s| s.to_string()).collect();
        for c in CONTENTS.iter().chain(CMU) { texts.extend(c.vps.iter().chain(c.neutral).map(|s| s.to_string())); }
        for s in STYLES { texts.extend(s.subjects.iter().chain(s.adverbs).chain(s.loco).map(|s| s.to_string())); }
        for (_, kit) in cmu_rows() { texts.extend(kit); }
        let unknown: Vec<String> = texts.iter().flat_map(|t| words(&t.replace("{p}", "his her their")).into_iter().map(move |w| (w, t)))
            .filter(|(w, _)| analyse(w).is_none() && !w.ends_with("ly") && w != "'s").map(|(w, t)| format!("{w:?} in {t:?}")).collect();
        assert!(unknown.is_empty(), "unknown words: {unknown:?}");
    }

    #[test]
    fn lines_round_trip_and_errors() {
        for seed in 0..5 { for c in captions_for(&Label::Bandai { content: "guide", style: "chimpira" }, seed).unwrap() {
            let l = humanml3d_line(&c);
            let p = parse_humanml3d_line(&l).unwrap();
            assert_eq!((p.caption.as_str(), p.tokens.join(" "), p.start, p.end), (c.as_str(), pos_tokens(&c), 0.0, 0.0));
        } }
        let real = parse_humanml3d_line("a man walks forward.#a/DET man/NOUN walk/VERB forward/ADV#1.5#4.25\n").unwrap();
        assert_eq!((real.tokens.len(), real.start, real.end), (4, 1.5, 4.25));
        for bad in ["no fields", "a#b#0.0", "a#b#0.0#0.0#x", "a#b#zero#0.0", "a#b#0.0#", "a#b#0.0#nan", "#a/DET#0.0#0.0"] {
            assert!(parse_humanml3d_line(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn every_cmu_row() {
        for (desc, kit) in cmu_rows() {
            let caps = captions_for(&Label::Cmu { description: &desc, sentences: &kit }, 3).unwrap();
            check(&caps, &desc, 4.max(kit.len()), 12);
            for k in &kit { assert!(caps.contains(&finish(k)), "{k} missing in {caps:?}"); }
        }
        let kit = vec!["A person takes a step forward and then kicks a ball,".to_string()];
        let caps = captions_for(&Label::Cmu { description: "kick", sentences: &kit }, 1).unwrap();
        assert_eq!(caps[0], "a person takes a step forward and then kicks a ball.");
        let composed = captions_for(&Label::Cmu { description: "walk, jump", sentences: &[] }, 1).unwrap();
        assert!(composed.iter().any(|c| c.contains(" and then ")), "{composed:?}");
        assert!(captions_for(&Label::Cmu { description: "cartwheel", sentences: &[] }, 0).unwrap_err().contains("cartwheel"));
    }

    #[test]
    #[ignore]
    fn print_samples() {
        for (l, seed) in [(Label::Bandai { content: "walk-turn-left", style: "elderly" }, 1), (Label::Bandai { content: "bow", style: "chimpira" }, 2),
            (Label::Cmu { description: "slow walk", sentences: &["A person is slowly walking straight forward.".to_string()] }, 3)] {
            for c in captions_for(&l, seed).unwrap() { println!("{}", humanml3d_line(&c)); }
            println!();
        }
    }
}
