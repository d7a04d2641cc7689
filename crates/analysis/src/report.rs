//! The HTML report: one self-contained page (images inlined as data URIs) with the training
//! curves, Table 1, Tables 2–4 with the failure modes, and a gallery of GIFs, a few per
//! behaviour label, each captioned with its evidence. A small script marks on the page how
//! many images decoded (`<body data-images-ok="k/n">`), which the browser test reads.

use base64::Engine as _;

use crate::behaviour::{EpisodeLabels, LABELS};
use crate::eval::ToolSummary;
use crate::tables::{Counts, Tables};

/// One gallery entry.
pub struct GalleryItem {
    /// The label shown.
    pub label: String,
    /// The trace file.
    pub trace: String,
    /// Evidence of the label.
    pub evidence: String,
    /// The labelled steps.
    pub steps: [usize; 2],
    /// Whether the episode succeeded.
    pub success: bool,
    /// The GIF.
    pub gif: Vec<u8>,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn data_uri(mime: &str, bytes: &[u8]) -> String {
    format!(
        "data:{mime};base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

fn counts_table(
    title: &str,
    rows: &std::collections::BTreeMap<String, Counts>,
    cols: &[&str],
) -> String {
    let mut s = format!(
        "<h3>{}</h3><table><tr><th></th><th>episodes</th><th>successes</th>",
        esc(title)
    );
    for c in cols {
        s += &format!("<th>{}</th>", esc(c));
    }
    s += "</tr>";
    for (k, r) in rows {
        s += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td>",
            esc(k),
            r.episodes,
            r.successes
        );
        for c in cols {
            let n = r.counts.get(*c).copied().unwrap_or(0);
            s += &format!(
                "<td>{n} ({:.0} %)</td>",
                100.0 * n as f64 / r.episodes.max(1) as f64
            );
        }
        s += "</tr>";
    }
    if rows.is_empty() {
        s += &format!(
            "<tr><td colspan=\"{}\">no episodes</td></tr>",
            cols.len() + 3
        );
    }
    s + "</table>"
}

/// Picks up to `per_label` episodes per label for the gallery, successes first: returns
/// (label index in `labelled`'s episode, label) pairs.
pub fn pick_gallery(labelled: &[EpisodeLabels], per_label: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for name in LABELS {
        let mut hits: Vec<(usize, usize)> = labelled
            .iter()
            .enumerate()
            .filter_map(|(e, ep)| {
                ep.labels
                    .iter()
                    .position(|l| l.label == name)
                    .map(|l| (e, l))
            })
            .collect();
        hits.sort_by_key(|(e, _)| !labelled[*e].success);
        out.extend(hits.into_iter().take(per_label));
    }
    out
}

/// The whole page.
pub fn html(
    title: &str,
    note: &str,
    figure_png: &[u8],
    table1: &std::collections::BTreeMap<String, ToolSummary>,
    labelled: &[EpisodeLabels],
    tables: &Tables,
    gallery: &[GalleryItem],
) -> String {
    let mut s = String::new();
    s += &format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>\
body{{font-family:sans-serif;margin:2em;max-width:1400px;color:#222}}\
table{{border-collapse:collapse;margin:0.5em 0 1.5em}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
th{{background:#eee}}.gallery{{display:flex;flex-wrap:wrap;gap:14px}}figure{{margin:0;width:260px;font-size:12px}}\
figure img{{width:240px;image-rendering:pixelated;border:1px solid #999}}code{{font-size:12px}}</style></head><body>\
<h1>{t}</h1><p>{n}</p>",
        t = esc(title),
        n = esc(note)
    );
    s += "<h2>Training curves (the paper's Figure 2)</h2>";
    s += &format!(
        "<img id=\"curves\" alt=\"training curves\" src=\"{}\">",
        data_uri("image/png", figure_png)
    );
    s += "<h2>Table 1 — success, reward and episode length per tool (95 % intervals)</h2>";
    s += "<table><tr><th>tool</th><th>episodes</th><th>success</th><th>95 % CI</th><th>mean reward</th><th>95 % CI</th><th>mean length</th><th>95 % CI</th></tr>";
    for (g, r) in table1 {
        s += &format!(
            "<tr><td>{}</td><td>{}</td><td>{:.1} %</td><td>[{:.1}, {:.1}] %</td><td>{:.1}</td><td>[{:.1}, {:.1}]</td><td>{:.1}</td><td>[{:.1}, {:.1}]</td></tr>",
            esc(g),
            r.episodes,
            100.0 * r.success_rate,
            100.0 * r.success_rate_ci95[0],
            100.0 * r.success_rate_ci95[1],
            r.mean_reward,
            r.mean_reward_ci95[0],
            r.mean_reward_ci95[1],
            r.mean_length,
            r.mean_length_ci95[0],
            r.mean_length_ci95[1]
        );
    }
    s += "</table><p>95 % intervals: success, Wilson score; reward and length, percentile bootstrap of the mean (10,000 resamples).</p>";
    s += "<h2>Behaviours (Tables 2–4) and failure modes</h2>";
    s += "<p>Definitions and thresholds: <code>docs/BEHAVIOURS.md</code>.</p>";
    s += &counts_table(
        "Table 2 — L tool with its tip facing away from the object, by arena half",
        &tables.table2_l_tip_away,
        &["I_like", "T_like", "other"],
    );
    s += &counts_table(
        "Table 3 — I tool, by arena half",
        &tables.table3_i,
        &["wide_sweep", "hitting", "other"],
    );
    s += &counts_table(
        "Table 4 — correcting and throwing, by tool",
        &tables.table4_correct_throw,
        &["correcting", "throwing"],
    );
    s += &counts_table(
        "Failure modes of the failed episodes, by tool",
        &tables.failures,
        &[
            "never_grasped",
            "grasp_lost",
            "object_out_of_reach",
            "flailing",
        ],
    );
    s += &format!(
        "<h2>Gallery</h2><p>Up to a few episodes per label ({} episodes analysed). Each caption is the label's evidence.</p><div class=\"gallery\">",
        labelled.len()
    );
    for g in gallery {
        s += &format!(
            "<figure id=\"{id}\"><img alt=\"{label} in {trace}\" src=\"{src}\"><figcaption><b>{label}</b> — {trace} ({outcome}), steps {a}–{b}: {ev}</figcaption></figure>",
            id = esc(&format!("{}-{}", g.label, g.trace)),
            label = esc(&g.label),
            trace = esc(&g.trace),
            outcome = if g.success { "success" } else { "failure" },
            a = g.steps[0],
            b = g.steps[1],
            ev = esc(&g.evidence),
            src = data_uri("image/gif", &g.gif)
        );
    }
    if gallery.is_empty() {
        s += "<p>No labelled episodes.</p>";
    }
    s += "</div><p id=\"image-check\"></p><script>\
window.addEventListener('load',function(){var im=document.images,ok=0;\
for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}\
document.body.setAttribute('data-images-ok',ok+'/'+im.length);\
document.getElementById('image-check').textContent=ok+' of '+im.length+' images loaded';});</script></body></html>";
    s
}
