//! OSWorld's accessibility tree (`GET /accessibility` → `{"AT": "<desktop-frame ...>"}`) as the
//! typed UI-element list the `rules` critic and the viewer use.
//!
//! The server writes one XML element per AT-SPI node: the tag is the role (`push-button`,
//! `text`, `check-box`, ...), `name` the accessible name, `st:*` the states, `cp:screencoord` and
//! `cp:size` the on-screen geometry (only for visible, showing nodes) and the text content the
//! node's text. Kept are the nodes a user could see: showing and visible, with a non-empty box on
//! the screen, and either a label or an interactive role — close to the filter OSWorld's own
//! agents apply before linearising the tree (`heuristic_retrieve.filter_nodes`).

use harness::{Rect, ScrollState, Size, UiElement};

/// Why the tree could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("accessibility tree: {0}")]
pub struct A11yError(pub String);

fn is_ns(uri: Option<&str>, suffix: &str) -> bool {
    // Ubuntu's server and older Windows/deskat dumps use different URIs for the same namespaces.
    uri.is_some_and(|u| u.ends_with(&format!("/ns/{suffix}")) || u.contains(&format!("{suffix}.at-spi.gnome.org")))
}

fn attr<'a>(node: roxmltree::Node<'a, 'a>, ns: &str, name: &str) -> Option<&'a str> {
    node.attributes().find(|a| a.name() == name && is_ns(a.namespace(), ns)).map(|a| a.value())
}

fn state(node: roxmltree::Node<'_, '_>, name: &str) -> bool {
    attr(node, "state", name).is_some_and(|v| v.eq_ignore_ascii_case("true"))
}

fn pair(s: &str) -> Option<(i64, i64)> {
    let inner = s.trim().strip_prefix('(')?.strip_suffix(')')?;
    let (a, b) = inner.split_once(',')?;
    Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
}

const CLICKABLE_ROLES: &[&str] = &[
    "push-button",
    "toggle-button",
    "check-box",
    "radio-button",
    "menu-item",
    "check-menu-item",
    "radio-menu-item",
    "menu",
    "link",
    "combo-box",
    "list-item",
    "page-tab",
    "tree-item",
    "table-cell",
    "icon",
    "button",
    "split-button",
    "spin-button",
];

const EDITABLE_ROLES: &[&str] = &["entry", "text", "password-text", "editbar", "search-box", "spin-button", "document-text", "paragraph"];

fn clean_role(tag: &str) -> String {
    tag.replace(['-', ' '], "_")
}

/// The visible elements of an `AT` XML string, in document order, clipped to `screen`.
pub fn parse(xml: &str, screen: Size) -> Result<Vec<UiElement>, A11yError> {
    let doc = roxmltree::Document::parse_with_options(xml, roxmltree::ParsingOptions { allow_dtd: true, ..Default::default() })
        .map_err(|e| A11yError(e.to_string()))?;
    let screen_rect = Rect::from_xywh(0, 0, screen.width as i32, screen.height as i32);
    let mut out = Vec::new();
    for node in doc.descendants().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        let (Some(pos), Some(size)) = (attr(node, "component", "screencoord").and_then(pair), attr(node, "component", "size").and_then(pair)) else {
            continue;
        };
        if !(state(node, "showing") && (state(node, "visible") || attr(node, "state", "visible").is_none())) {
            continue;
        }
        if size.0 <= 0 || size.1 <= 0 {
            continue;
        }
        let clamp = |v: i64| v.clamp(i64::from(i32::MIN / 2), i64::from(i32::MAX / 2)) as i32;
        let bounds = Rect::from_xywh(clamp(pos.0), clamp(pos.1), clamp(size.0), clamp(size.1)).intersect(&screen_rect);
        if bounds.is_empty() {
            continue;
        }
        let name = node.attribute("name").unwrap_or("").trim();
        let own_text: String = node.children().filter(|c| c.is_text()).filter_map(|c| c.text()).collect::<String>().trim().to_string();
        let text = if name.is_empty() {
            own_text
        } else if own_text.is_empty() || own_text == name {
            name.to_string()
        } else {
            format!("{name}: {own_text}")
        };
        let editable = state(node, "editable") || (EDITABLE_ROLES.contains(&tag) && state(node, "focusable"));
        let checkable = state(node, "checkable") || matches!(tag, "check-box" | "radio-button" | "toggle-button" | "check-menu-item" | "radio-menu-item");
        let clickable = CLICKABLE_ROLES.contains(&tag) || node.attributes().any(|a| is_ns(a.namespace(), "action") && a.name().contains("click"));
        let scrollable = matches!(tag, "scroll-pane" | "scroll-bar") || state(node, "scrollable");
        if text.is_empty() && !clickable && !editable {
            continue;
        }
        out.push(UiElement {
            id: format!("a11y-{}", out.len()),
            role: clean_role(tag),
            text,
            bounds,
            clickable,
            editable,
            focused: state(node, "focused"),
            enabled: state(node, "enabled")
                || state(node, "sensitive")
                || attr(node, "state", "enabled").is_none() && attr(node, "state", "sensitive").is_none(),
            checked: checkable.then(|| state(node, "checked") || state(node, "pressed")),
            scrollable,
            scroll: scrollable.then(ScrollState::default),
            modal: state(node, "modal"),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIXTURE: &str = include_str!("../../tests/data/osworld_a11y_gedit.xml");

    #[test]
    fn reads_the_dump() {
        let els = parse(FIXTURE, Size { width: 1920, height: 1080 }).unwrap();
        let by_text = |t: &str| els.iter().find(|e| e.text == t).unwrap_or_else(|| panic!("no element {t:?} in {els:#?}"));
        let save = by_text("Save");
        assert_eq!(save.role, "push_button");
        assert_eq!(save.bounds, Rect::from_xywh(1718, 46, 73, 34));
        assert!(save.clickable && save.enabled && !save.editable);
        let doc = els.iter().find(|e| e.role == "text" && e.editable).unwrap();
        assert!(doc.focused, "{doc:?}");
        assert!(doc.text.contains("Hello"), "{doc:?}");
        let check = els.iter().find(|e| e.role == "check_box").unwrap();
        assert_eq!(check.checked, Some(true));
        // Hidden (showing=false) nodes and nodes without geometry are gone; ids are dense.
        assert!(els.iter().all(|e| e.text != "Hidden menu"));
        assert!(els.iter().enumerate().all(|(i, e)| e.id == format!("a11y-{i}")));
        // Everything lies on the screen.
        assert!(els.iter().all(|e| e.bounds.right <= 1920 && e.bounds.bottom <= 1080 && e.bounds.left >= 0));
    }

    /// A real answer of OSWorld's server, over a GTK 3 window (`scripts/osworld_a11y_dump.sh`).
    #[test]
    fn reads_a_real_server_dump() {
        let els = parse(include_str!("../../tests/data/osworld_a11y_gtk.xml"), Size { width: 1920, height: 1080 }).unwrap();
        let roles: Vec<&str> = els.iter().map(|e| e.role.as_str()).collect();
        assert_eq!(roles, ["frame", "push_button", "push_button", "check_box", "text", "text"], "{els:#?}");
        let save = &els[2];
        assert_eq!((save.text.as_str(), save.bounds), ("Save", Rect::from_xywh(174, 80, 66, 34)));
        assert!(save.clickable && save.enabled && !save.editable && !save.focused);
        assert_eq!(els[3].checked, Some(true));
        let entry = &els[4];
        assert!(entry.editable && !entry.focused && entry.text == "search term", "{entry:?}");
        let view = &els[5];
        assert!(view.editable && view.focused && view.text == "Hello world\nsecond line", "{view:?}");
        assert_eq!(els[0].text, "notes.txt - precritic fixture");
    }

    #[test]
    fn bad_xml_is_an_error() {
        assert!(parse("<desktop-frame><a></desktop-frame>", Size { width: 10, height: 10 }).is_err());
    }
}
