//! The paper's Tables 2–4 (and a table of failure modes) from labelled episodes.

use std::collections::BTreeMap;

use serde::Serialize;

use corvid_env::env::Half;

use crate::behaviour::EpisodeLabels;

/// Counts of labels over a set of episodes.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    /// Episodes in the set.
    pub episodes: usize,
    /// Of them, successful.
    pub successes: usize,
    /// Episodes per category.
    pub counts: BTreeMap<String, usize>,
}

impl Counts {
    fn add(&mut self, e: &EpisodeLabels, categories: &[&str]) {
        self.episodes += 1;
        self.successes += e.success as usize;
        for c in categories {
            *self.counts.entry(c.to_string()).or_default() += 1;
        }
    }
}

/// Tables 2–4 and the failure modes.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Tables {
    /// Table 2: L episodes whose tip faced away from the object, by arena half: `I_like`
    /// (sweep with the shaft), `T_like` (the tip maneuvered around the object: hook), `other`.
    pub table2_l_tip_away: BTreeMap<String, Counts>,
    /// Table 3: I episodes by arena half: `wide_sweep`, `hitting`, `other`.
    pub table3_i: BTreeMap<String, Counts>,
    /// Table 4: per tool, episodes with `correcting` and with `throwing`.
    pub table4_correct_throw: BTreeMap<String, Counts>,
    /// Failed episodes per tool by failure mode.
    pub failures: BTreeMap<String, Counts>,
}

fn half_name(h: Half) -> String {
    match h {
        Half::Upper => "upper".into(),
        Half::Lower => "lower".into(),
    }
}

/// Builds the tables.
pub fn tables(episodes: &[EpisodeLabels]) -> Tables {
    let mut t = Tables::default();
    for e in episodes {
        if e.tool == "L" && e.has("tip_away") {
            let mut c = Vec::new();
            if e.has("sweep") {
                c.push("I_like");
            }
            if e.has("hook") {
                c.push("T_like");
            }
            if c.is_empty() {
                c.push("other");
            }
            t.table2_l_tip_away
                .entry(half_name(e.half))
                .or_default()
                .add(e, &c);
        }
        if e.tool == "I" {
            let mut c = Vec::new();
            if e.has("sweep") {
                c.push("wide_sweep");
            }
            if e.has("hitting") {
                c.push("hitting");
            }
            if c.is_empty() {
                c.push("other");
            }
            t.table3_i.entry(half_name(e.half)).or_default().add(e, &c);
        }
        let c: Vec<&str> = ["correcting", "throwing"]
            .into_iter()
            .filter(|l| e.has(l))
            .collect();
        t.table4_correct_throw
            .entry(e.tool.clone())
            .or_default()
            .add(e, &c);
        if !e.success {
            let c: Vec<&str> = [
                "never_grasped",
                "grasp_lost",
                "object_out_of_reach",
                "flailing",
            ]
            .into_iter()
            .filter(|l| e.has(l))
            .collect();
            t.failures.entry(e.tool.clone()).or_default().add(e, &c);
        }
    }
    t
}

fn block(title: &str, rows: &BTreeMap<String, Counts>, cols: &[&str]) -> String {
    let mut s = format!("{title}\n{:<8} {:>8} {:>9}", "", "episodes", "successes");
    for c in cols {
        s += &format!(" {c:>20}");
    }
    s += "\n";
    for (k, r) in rows {
        s += &format!("{k:<8} {:>8} {:>9}", r.episodes, r.successes);
        for c in cols {
            let n = r.counts.get(*c).copied().unwrap_or(0);
            let pct = 100.0 * n as f64 / r.episodes.max(1) as f64;
            s += &format!(" {:>20}", format!("{n} ({pct:.0}%)"));
        }
        s += "\n";
    }
    if rows.is_empty() {
        s += "(no episodes)\n";
    }
    s
}

/// The tables as text.
pub fn tables_text(t: &Tables) -> String {
    [
        block(
            "Table 2 — L tool, tip facing away from the object, by arena half",
            &t.table2_l_tip_away,
            &["I_like", "T_like", "other"],
        ),
        block(
            "Table 3 — I tool, by arena half",
            &t.table3_i,
            &["wide_sweep", "hitting", "other"],
        ),
        block(
            "Table 4 — correcting and throwing, by tool",
            &t.table4_correct_throw,
            &["correcting", "throwing"],
        ),
        block(
            "Failure modes of failed episodes, by tool",
            &t.failures,
            &[
                "never_grasped",
                "grasp_lost",
                "object_out_of_reach",
                "flailing",
            ],
        ),
    ]
    .join("\n")
}
