//! The victim report handed in after a run: every victim with its id, position, when it was
//! found, its state, the operators' notes, the keyframe images that show it and a crop of the
//! map round it. HTML for people, CSV for spreadsheets; the images go in a folder beside the
//! report (`REPORT_files/`), named in both.

use super::clock;
use super::map_picture::MapPicture;
use crate::mission::MissionKeyframe;
use anyhow::{Context, Result};
use glam::DVec2;
use proto::messages::{Landmark, LandmarkKind, VictimState};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Side of the map crop round each victim (m).
const CROP_SIDE: f64 = 4.0;

/// One victim's row of the report, with the files written for it.
#[derive(Clone, Debug, PartialEq)]
pub struct VictimEntry {
    /// The victim.
    pub landmark: Landmark,
    /// Its evidence images, relative to the report's folder.
    pub images: Vec<String>,
    /// The map crop, relative to the report's folder.
    pub map_crop: String,
}

/// The state as a rescuer reads it.
pub fn state_name(state: VictimState) -> &'static str {
    match state {
        VictimState::Unknown => "not judged",
        VictimState::Conscious => "conscious",
        VictimState::Unconscious => "unconscious",
        VictimState::Deceased => "deceased",
    }
}

/// The victims among `landmarks`, in the order they were found.
pub fn victims(landmarks: &[Landmark]) -> Vec<&Landmark> {
    let mut v: Vec<&Landmark> = landmarks
        .iter()
        .filter(|l| l.kind == LandmarkKind::Victim)
        .collect();
    v.sort_by(|a, b| a.created.total_cmp(&b.created).then(a.id.cmp(&b.id)));
    v
}

/// The folder beside `report` that holds its images (`REPORT_files`).
pub fn files_folder(report: &Path) -> PathBuf {
    let stem = report
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "victims".into());
    report.with_file_name(format!("{stem}_files"))
}

/// Writes the images of every victim (its keyframes' colour images as JPEG and a map crop as
/// PNG) into the files folder of `report`; the entries naming them.
pub fn write_images(
    report: &Path,
    landmarks: &[Landmark],
    keyframes: &[MissionKeyframe],
    map: Option<&MapPicture>,
) -> Result<Vec<VictimEntry>> {
    let folder = files_folder(report);
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot make the folder {}", folder.display()))?;
    let folder_name = folder
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut entries = Vec::new();
    for victim in victims(landmarks) {
        let mut images = Vec::new();
        for id in &victim.evidence {
            let Some(k) = keyframes.iter().find(|k| k.id == *id) else {
                continue;
            };
            let name = format!("victim-{}-keyframe-{id}.jpg", victim.id);
            let i = &k.frame.intrinsics;
            let rgb: Vec<u8> = k.frame.rgb.iter().flatten().copied().collect();
            // A damaged frame costs its image, not the report.
            let Some(picture) = image::RgbImage::from_raw(i.width, i.height, rgb) else {
                eprintln!(
                    "warning: keyframe {id}: its image is not {}×{}; left out of the report",
                    i.width, i.height
                );
                continue;
            };
            let path = folder.join(&name);
            picture
                .save_with_format(&path, image::ImageFormat::Jpeg)
                .with_context(|| format!("cannot write {}", path.display()))?;
            images.push(format!("{folder_name}/{name}"));
        }
        let mut map_crop = String::new();
        if let Some(map) = map {
            let name = format!("victim-{}-map.png", victim.id);
            let path = folder.join(&name);
            map.crop(DVec2::new(victim.position.x, victim.position.y), CROP_SIDE)
                .save_with_format(&path, image::ImageFormat::Png)
                .with_context(|| format!("cannot write {}", path.display()))?;
            map_crop = format!("{folder_name}/{name}");
        }
        entries.push(VictimEntry {
            landmark: victim.clone(),
            images,
            map_crop,
        });
    }
    Ok(entries)
}

/// A CSV field, quoted when it must be (RFC 4180); a note a spreadsheet would take for a
/// formula gets a leading apostrophe.
fn csv_field(text: &str) -> String {
    let text = if text.starts_with(['=', '+', '-', '@']) && text.parse::<f64>().is_err() {
        format!("'{text}")
    } else {
        text.to_string()
    };
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text
    }
}

/// The report as CSV: one row per victim.
pub fn csv(entries: &[VictimEntry], start: f64) -> String {
    let mut out = String::from(
        "id,x_m,y_m,z_m,found_s,found_since_start,status,author,notes,images,map_crop\n",
    );
    for e in entries {
        let l = &e.landmark;
        let fields = [
            l.id.to_string(),
            format!("{:.3}", l.position.x),
            format!("{:.3}", l.position.y),
            format!("{:.3}", l.position.z),
            format!("{:.2}", l.created),
            clock(l.created - start),
            state_name(l.victim_state).to_string(),
            l.author.clone(),
            l.note.clone(),
            e.images.join(";"),
            e.map_crop.clone(),
        ];
        let row: Vec<String> = fields.iter().map(|f| csv_field(f)).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// Text made safe inside HTML.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// The report as one HTML page (images linked from the files folder).
pub fn html(title: &str, entries: &[VictimEntry], start: f64) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #999;padding:.4em;vertical-align:top}}img{{max-width:320px}}</style>\n\
         </head><body>\n<h1>{t}</h1>\n<p>{n} victim(s). Positions are in the map frame (m), \
         times since the start of the run (robot clock in brackets).</p>\n<table>\n<tr><th>Id</th><th>Position (m)</th>\
         <th>Found</th><th>Status</th><th>Notes</th><th>Map</th><th>Evidence</th></tr>\n",
        t = escape(title),
        n = entries.len()
    );
    for e in entries {
        let l = &e.landmark;
        let _ = write!(
            out,
            "<tr id=\"victim-{id}\"><td>{id}</td><td>x {x:.2}<br>y {y:.2}<br>z {z:.2}</td>\
             <td>{clock} ({s:.1} s)</td><td>{state}</td><td>{note}<br><small>by {author}</small></td><td>",
            id = l.id,
            x = l.position.x,
            y = l.position.y,
            z = l.position.z,
            clock = clock(l.created - start),
            s = l.created,
            state = state_name(l.victim_state),
            note = escape(&l.note),
            author = escape(&l.author),
        );
        if !e.map_crop.is_empty() {
            let _ = write!(
                out,
                "<img src=\"{}\" alt=\"map round victim {}\">",
                escape(&e.map_crop),
                l.id
            );
        }
        out.push_str("</td><td>");
        if e.images.is_empty() {
            out.push_str("no keyframe shows it");
        }
        for image in &e.images {
            let _ = write!(
                out,
                "<a href=\"{src}\"><img src=\"{src}\" alt=\"keyframe showing victim {id}\"></a> ",
                src = escape(image),
                id = l.id
            );
        }
        out.push_str("</td></tr>\n");
    }
    out.push_str("</table>\n</body></html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::geometry::Point3;

    fn victim(id: u64, created: f64, note: &str) -> Landmark {
        Landmark {
            id,
            revision: 1,
            kind: LandmarkKind::Victim,
            position: Point3 {
                x: 1.5,
                y: -2.25,
                z: 0.0,
            },
            victim_state: VictimState::Conscious,
            note: note.into(),
            author: "station-1".into(),
            created,
            evidence: vec![],
        }
    }

    #[test]
    fn victims_come_in_the_order_found_without_other_landmarks() {
        let mut hazard = victim(1, 1.0, "");
        hazard.kind = LandmarkKind::Hazard;
        let all = [victim(5, 30.0, ""), hazard, victim(2, 70.0, "")];
        let ids: Vec<u64> = victims(&all).iter().map(|l| l.id).collect();
        assert_eq!(ids, vec![5, 2]);
    }

    #[test]
    fn csv_quotes_what_would_break_a_row_and_html_escapes_markup() {
        let entry = VictimEntry {
            landmark: victim(4, 125.5, "trapped, \"legs\" pinned\n<b>call medic</b>"),
            images: vec!["r_files/victim-4-keyframe-2.jpg".into()],
            map_crop: "r_files/victim-4-map.png".into(),
        };
        let text = csv(std::slice::from_ref(&entry), 0.0);
        let row = text.lines().nth(1).expect("a row");
        assert!(row.starts_with(
            "4,1.500,-2.250,0.000,125.50,02:05.5,conscious,station-1,\"trapped, \"\"legs\"\" pinned"
        ));
        assert!(
            text.trim_end()
                .ends_with("r_files/victim-4-keyframe-2.jpg,r_files/victim-4-map.png")
        );
        let page = html("Run", &[entry], 0.0);
        assert!(page.contains("&lt;b&gt;call medic&lt;/b&gt;"));
        assert!(!page.contains("<b>call medic"));
        assert!(page.contains("src=\"r_files/victim-4-map.png\""));
        assert!(page.contains("02:05.5"));
    }
}
