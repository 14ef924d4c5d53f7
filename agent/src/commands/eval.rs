//! `agent eval`: scores a trajectory against benchmark relations or a simulator's true one.

/// Prints the trajectory's errors; writes the relation errors' picture if asked.
pub fn evaluate(
    trajectory: &std::path::Path,
    relations: Option<&std::path::Path>,
    truth: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    use crate::eval::{absolute_error, read_relations, read_trajectory, relation_error};
    use std::io::Write;
    // Written, not printed: a closed pipe (`| head`) is then an error, not a panic.
    let mut out = std::io::stdout().lock();
    let estimate = read_trajectory(trajectory)?;
    if let Some(path) = relations {
        let relations = read_relations(path)?;
        anyhow::ensure!(
            !relations.is_empty(),
            "{} holds no relations: nothing to score against",
            path.display()
        );
        let e = relation_error(&estimate, &relations);
        writeln!(
            out,
            "translation error  {:.4} ± {:.4} m",
            e.translation.mean, e.translation.std
        )?;
        writeln!(
            out,
            "rotation error     {:.3} ± {:.3} °",
            e.rotation_deg.mean, e.rotation_deg.std
        )?;
        writeln!(
            out,
            "relations matched  {} of {} ({} left out: a stamp with no pose within {} ms)",
            e.matched,
            e.total,
            e.left_out.len(),
            crate::eval::STAMP_TOLERANCE * 1e3
        )?;
        // A trajectory that stops short would otherwise be scored on the part it has.
        anyhow::ensure!(
            !e.too_many_left_out(),
            "{} of {} relations of {} have no pose in {} (the first at t1 = {:.6} s): more than {} % left out, so the score is not the trajectory's",
            e.left_out.len(),
            e.total,
            path.display(),
            trajectory.display(),
            e.left_out.first().copied().unwrap_or(f64::NAN),
            crate::eval::MOST_LEFT_OUT * 100.0
        );
        if let Some(plot) = plot {
            crate::eval::plot::error_plot(&e.per_relation)
                .save(plot)
                .map_err(|err| {
                    anyhow::anyhow!("cannot write the plot {}: {err}", plot.display())
                })?;
        }
    }
    if let Some(path) = truth {
        let truth = read_trajectory(path)?;
        let (ate, n) = absolute_error(&estimate, &truth)?;
        writeln!(
            out,
            "absolute error     {:.4} ± {:.4} m over {n} poses",
            ate.mean, ate.std
        )?;
    }
    Ok(())
}
