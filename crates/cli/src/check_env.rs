//! `corvid check-env`: the environment checker's report.

use super::*;

pub(crate) fn cmd_check_env() -> Result<()> {
    let results = check::check_env();
    let mut failed = 0;
    for r in &results {
        say!(
            "{} {:32} {}",
            if r.passed { "PASS" } else { "FAIL" },
            r.name,
            r.detail
        );
        failed += (!r.passed) as usize;
    }
    if failed > 0 {
        bail!("{failed} of {} environment checks failed", results.len());
    }
    say!("all {} environment checks passed", results.len());
    Ok(())
}
