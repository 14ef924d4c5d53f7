//! The review's timeline: scrub, play, pause and speed.

use egui::RichText;

/// Where a review stands and how it plays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Playback {
    /// The moment shown (s, session time).
    pub time: f64,
    /// Playing (else paused).
    pub playing: bool,
    /// Session seconds per wall-clock second.
    pub speed: f64,
}

/// `seconds` as minutes and seconds.
pub fn clock(seconds: f64) -> String {
    agent::export::clock(seconds)
}

/// Draws the bar for a session spanning `span`.
pub fn show(ui: &mut egui::Ui, playback: &mut Playback, span: (f64, f64), damage: Option<&str>) {
    ui.horizontal(|ui| {
        let label = if playback.playing { "Pause" } else { "Play" };
        if ui
            .button(RichText::new(label).size(16.0))
            .on_hover_text("play or pause the recording")
            .clicked()
        {
            if !playback.playing && playback.time >= span.1 {
                playback.time = span.0;
            }
            playback.playing = !playback.playing;
        }
        ui.label(format!(
            "{} / {}",
            clock(playback.time - span.0),
            clock(span.1 - span.0)
        ));
        for speed in [0.5, 1.0, 2.0, 4.0, 8.0, 16.0] {
            ui.selectable_value(&mut playback.speed, speed, format!("{speed}x"));
        }
        ui.spacing_mut().slider_width = (ui.available_width() - 60.0).max(100.0);
        let slider = egui::Slider::new(&mut playback.time, span.0..=span.1.max(span.0 + 1e-3))
            .show_value(false)
            .text("time");
        if ui.add(slider).dragged() {
            playback.playing = false;
        }
    });
    if let Some(damage) = damage {
        ui.label(
            RichText::new(format!(
                "the recording ends early (what follows was damaged: {damage})"
            ))
            .color(egui::Color32::YELLOW),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_reads_minutes_and_seconds() {
        assert_eq!(clock(0.0), "00:00.0");
        assert_eq!(clock(125.25), "02:05.2");
    }
}
