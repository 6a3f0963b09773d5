//! Element lists for sources that have none: a detector (OmniParser V2's `/parse/` server, wired
//! in the binary) and the paper's merge with metadata.
//!
//! OmniParser answers `parsed_content_list` entries `{type, bbox: [x1, y1, x2, y2] in 0–1 of the
//! image, interactivity, content, source}` ([`from_omniparser`]). Where a step already has a
//! metadata list (an accessibility tree, AITZ's boxes), OS-Oracle keeps the detected elements whose
//! IoU with some metadata element exceeds 0.7 ([`keep_confirmed`]); where it has none, the detected
//! list is used as is.

use harness::{Rect, Size, UiElement};
use serde_json::Value;

use super::SynthError;

/// The IoU above which a detected element counts as confirmed by metadata.
pub const CONFIRM_IOU: f64 = 0.7;

/// Detects the elements of a screenshot.
pub trait ElementDetector: Send + Sync {
    /// Its spec (`omniparser:URL`), recorded in the settings.
    fn name(&self) -> String;
    /// The elements of the encoded screenshot `image` of `size` pixels.
    fn detect(&self, image: &[u8], size: Size) -> Result<Vec<UiElement>, SynthError>;
}

/// OmniParser's `parsed_content_list` as elements in pixels of `size`; `what` names the response
/// in errors.
pub fn from_omniparser(list: &Value, size: Size, what: &str) -> Result<Vec<UiElement>, SynthError> {
    let bad = |i: usize, field: &str, message: String| SynthError::Record {
        path: what.into(),
        record: format!("parsed_content_list[{i}]"),
        field: field.into(),
        message,
    };
    let items = list.as_array().ok_or_else(|| SynthError::Record {
        path: what.into(),
        record: "response".into(),
        field: "parsed_content_list".into(),
        message: "not a list".into(),
    })?;
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let mut out = Vec::with_capacity(items.len());
    for (i, e) in items.iter().enumerate() {
        let bbox: Vec<f64> = e.get("bbox").and_then(Value::as_array).map(|b| b.iter().filter_map(Value::as_f64).collect()).unwrap_or_default();
        let [x1, y1, x2, y2] = bbox[..] else {
            return Err(bad(i, "bbox", format!("expected [x1, y1, x2, y2], got {}", e.get("bbox").unwrap_or(&Value::Null))));
        };
        if !(0.0..=1.0).contains(&x1) || !(0.0..=1.0).contains(&y2) || x2 < x1 || y2 < y1 || x2 > 1.0 || y1 < 0.0 {
            return Err(bad(i, "bbox", format!("[{x1}, {y1}, {x2}, {y2}] is not a box in 0–1 of the image")));
        }
        let kind = e.get("type").and_then(Value::as_str).unwrap_or("icon");
        let interactive = e.get("interactivity").and_then(Value::as_bool).unwrap_or(kind == "icon");
        let bounds = Rect { left: (x1 * w).round() as i32, top: (y1 * h).round() as i32, right: (x2 * w).round() as i32, bottom: (y2 * h).round() as i32 };
        let text = e.get("content").and_then(Value::as_str).unwrap_or_default().trim();
        out.push(UiElement::detected(format!("omniparser{i}"), kind, text, bounds, interactive));
    }
    Ok(out)
}

/// The detected elements that some metadata element confirms (IoU above [`CONFIRM_IOU`]).
pub fn keep_confirmed(metadata: &[UiElement], detected: Vec<UiElement>) -> Vec<UiElement> {
    detected.into_iter().filter(|d| metadata.iter().any(|m| m.bounds.iou(&d.bounds) > CONFIRM_IOU)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn el(r: Rect) -> UiElement {
        from_omniparser(&serde_json::json!([{"type": "icon", "bbox": [0.0, 0.0, 0.1, 0.1], "interactivity": true, "content": "x"}]), Size::new(100, 100), "t")
            .map(|mut v| {
                v[0].bounds = r;
                v.remove(0)
            })
            .unwrap()
    }

    #[test]
    fn omniparser_boxes_become_pixel_elements_and_bad_boxes_name_their_index() {
        let list = serde_json::json!([
            {"type": "text", "bbox": [0.1, 0.2, 0.3, 0.4], "interactivity": false, "content": " Home ", "source": "box_ocr_content_ocr"},
            {"type": "icon", "bbox": [0.5, 0.5, 1.0, 1.0], "interactivity": true, "content": "Save", "source": "box_yolo_content_yolo"}
        ]);
        let els = from_omniparser(&list, Size::new(1000, 500), "resp").unwrap();
        assert_eq!(els[0].bounds, Rect { left: 100, top: 100, right: 300, bottom: 200 });
        assert_eq!((els[0].text.as_str(), els[0].clickable, els[1].clickable), ("Home", false, true));
        let err = from_omniparser(&serde_json::json!([{"bbox": [0.1, 0.2]}]), Size::new(10, 10), "resp").unwrap_err().to_string();
        assert!(err.contains("parsed_content_list[0]") && err.contains("bbox"), "{err}");
    }

    #[test]
    fn only_detections_that_metadata_confirms_are_kept() {
        let meta = vec![el(Rect::from_xywh(0, 0, 100, 100))];
        let same = el(Rect::from_xywh(2, 2, 100, 100));
        let shifted = el(Rect::from_xywh(40, 0, 100, 100));
        let kept = keep_confirmed(&meta, vec![same.clone(), shifted]);
        assert_eq!(kept, vec![same]);
    }
}
