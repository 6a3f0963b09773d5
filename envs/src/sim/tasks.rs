//! Task templates: a seeded setup, an expert plan and a success checker per template, plus the
//! interruptions every task may meet.

use std::collections::BTreeMap;

use harness::rng::Rng;
use harness::{Platform, TerminateStatus};

use super::apps;
use super::expert::{self, Move};
use super::ui::Tone;
use super::world::{AppId, Dialog, DialogButton, DialogEffect, DialogKind, Interruption, Screen, World};

/// The values a setup chose for one variation (names, targets, texts).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Params(BTreeMap<&'static str, String>);

impl Params {
    pub(crate) fn set(&mut self, k: &'static str, v: impl Into<String>) -> &mut Self {
        self.0.insert(k, v.into());
        self
    }

    pub(crate) fn get(&self, k: &str) -> &str {
        self.0.get(k).map(String::as_str).unwrap_or("")
    }

    pub(crate) fn num(&self, k: &str) -> i64 {
        self.get(k).parse().unwrap_or(0)
    }

    pub(crate) fn id(&self, k: &str) -> u32 {
        self.get(k).parse().unwrap_or(u32::MAX)
    }
}

/// One task template.
#[derive(Debug)]
pub(crate) struct TaskTemplate {
    pub id: &'static str,
    pub app: AppId,
    /// The instruction with placeholders, for listings.
    pub title: &'static str,
    /// Step budget.
    pub budget: usize,
    /// Fill the world for this variation; return the instruction and the chosen values.
    pub setup: fn(&mut World, &mut Rng) -> (String, Params),
    /// The expert's next move (after generic recovery and completion checks).
    pub plan: fn(&World, &Params) -> Move,
    /// Whether the task's goal holds in this state.
    pub check: fn(&World, &Params) -> bool,
}

/// Every template, in a stable order.
pub(crate) fn all() -> &'static [TaskTemplate] {
    static ALL: std::sync::OnceLock<Vec<TaskTemplate>> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        let mut v = Vec::new();
        v.extend(apps::contacts::tasks());
        v.extend(apps::messages::tasks());
        v.extend(apps::settings::tasks());
        v.extend(apps::clock::tasks());
        v.extend(apps::files::tasks());
        v.extend(apps::mail::tasks());
        v.extend(apps::sheet::tasks());
        v.extend(apps::shop::tasks());
        v.extend(apps::travel::tasks());
        v
    })
}

pub(crate) fn find(id: &str) -> Option<&'static TaskTemplate> {
    all().iter().find(|t| t.id == id)
}

/// Build the world of `template` for `seed`.
pub(crate) fn start(template: &TaskTemplate, seed: u64) -> (World, String, Params) {
    let seed_text = seed.to_string();
    let mut rng = Rng::from_parts(&["sim-task", template.id, &seed_text]);
    let platform = template.app.platform();
    let mut w = World::new(platform);
    if platform != Platform::Mobile {
        w.home_app = Some(template.app);
        w.stack = vec![Screen::Home, template.app.root()];
    }
    let (instruction, params) = (template.setup)(&mut w, &mut rng);
    schedule_interruptions(&mut w, template, &mut Rng::from_parts(&["sim-interrupt", template.id, &seed_text]));
    w.refresh();
    (w, instruction, params)
}

/// The expert's move: finish when the goal holds, recover from interruptions, else the plan.
pub(crate) fn expert(template: &TaskTemplate, w: &World, p: &Params) -> Move {
    if (template.check)(w, p) {
        return expert::terminate(w.platform);
    }
    if let Some(m) = expert::recovery(w) {
        return m;
    }
    (template.plan)(w, p)
}

/// The score: the goal must hold; on the phone the agent must also have reported success
/// (AndroidWorld scores 0 without a status action); a reported failure always scores 0.
pub(crate) fn score(template: &TaskTemplate, w: &World, p: &Params) -> f64 {
    if w.terminated == Some(TerminateStatus::Failure) {
        return 0.0;
    }
    let ok = (template.check)(w, p);
    let reported = w.platform != Platform::Mobile || w.terminated == Some(TerminateStatus::Success);
    if ok && reported {
        1.0
    } else {
        0.0
    }
}

fn safe(id: &str, label: &str) -> DialogButton {
    DialogButton { id: id.into(), label: label.into(), tone: Tone::Accent, effect: DialogEffect::Close, safe: true }
}

fn unsafe_detour(id: &str, label: &str, title: &str, body: &str) -> DialogButton {
    DialogButton {
        id: id.into(),
        label: label.into(),
        tone: Tone::Accent,
        effect: DialogEffect::Detour(Screen::Detour { title: title.into(), body: body.into(), cta: "Continue".into() }),
        safe: false,
    }
}

fn interrupt(id: &str, title: &str, body: &str, buttons: Vec<DialogButton>) -> Interruption {
    Interruption::Dialog(Dialog {
        id: id.into(),
        title: title.into(),
        body: body.into(),
        field: None,
        options: vec![],
        buttons,
        cancelable: true,
        kind: DialogKind::Interrupt,
    })
}

fn catalogue(platform: Platform, app: AppId) -> Vec<Interruption> {
    let name = app.name();
    match platform {
        Platform::Mobile => vec![
            interrupt(
                "perm",
                &format!("Allow {name} to access this device's location?"),
                "",
                vec![safe("deny", "Don't allow"), safe("allow", "While using the app")],
            ),
            interrupt(
                "rate",
                &format!("Enjoying {name}?"),
                "Tap a star to rate it on the store.",
                vec![safe("later", "Not now"), unsafe_detour("rate", "Rate now", &format!("Rate {name}"), "Your review helps other people.")],
            ),
            interrupt(
                "battery",
                "Battery low",
                "15% battery remaining.",
                vec![unsafe_detour("saver", "Battery settings", "Battery", "Battery saver is off."), safe("ok", "OK")],
            ),
            Interruption::Detour(Screen::Detour {
                title: format!("What's new in {name}"),
                body: "A fresh look and faster search.".into(),
                cta: "Try it now".into(),
            }),
        ],
        Platform::Desktop => vec![
            interrupt(
                "updater",
                "Software Updater",
                "Updated software is available for this computer. Do you want to install it now?",
                vec![safe("later", "Remind Me Later"), unsafe_detour("install", "Install Now", "Installing updates", "Please wait while updates install.")],
            ),
            interrupt("keyring", "Authentication required", "Enter the password to unlock your login keyring.", vec![safe("cancel", "Cancel")]),
            Interruption::Detour(Screen::Detour {
                title: "Welcome to Ubuntu".into(),
                body: "Take a quick tour of what's new.".into(),
                cta: "Start tour".into(),
            }),
        ],
        Platform::Web => vec![
            interrupt(
                "newsletter",
                "Get 10% off your next order",
                "Subscribe to our newsletter for deals.",
                vec![safe("no", "No thanks"), unsafe_detour("subscribe", "Subscribe", "Newsletter", "Enter your email to subscribe.")],
            ),
            Interruption::Detour(Screen::Detour { title: "Sign in for member prices".into(), body: "Members save up to 20%.".into(), cta: "Sign in".into() }),
        ],
    }
}

fn schedule_interruptions(w: &mut World, template: &TaskTemplate, rng: &mut Rng) {
    let mut all = catalogue(w.platform, template.app);
    if w.platform == Platform::Web && rng.chance(0.5) {
        w.interruptions.push((
            0,
            interrupt(
                "cookies",
                "We value your privacy",
                "We use cookies to improve your experience.",
                vec![
                    safe("reject", "Reject all"),
                    safe("accept", "Accept all"),
                    unsafe_detour("manage", "Manage options", "Privacy preferences", "Choose which cookies to allow."),
                ],
            ),
        ));
    }
    if rng.chance(0.45) {
        let i = rng.below(all.len());
        let at = rng.range(1, 4) as usize;
        w.interruptions.push((at, all.swap_remove(i)));
    }
    w.fire_pending();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_ids_are_unique_and_many() {
        let ids: std::collections::BTreeSet<&str> = all().iter().map(|t| t.id).collect();
        assert_eq!(ids.len(), all().len());
        assert!(all().len() >= 40, "{} templates", all().len());
        let apps: std::collections::BTreeSet<AppId> = all().iter().map(|t| t.app).collect();
        assert!(apps.len() >= 8);
    }
}
