//! Shop (web): a store with search, category chips and sorting, product pages with small
//! quantity buttons, a cart with adjacent Remove links, and a checkout form.

use harness::rng::Rng;
use harness::Rect;

use crate::sim::expert::{back, enter, fill, tap, Accept, Move, PressKind};
use crate::sim::tasks::{Params, TaskTemplate};
use crate::sim::ui::{Role, Tone, ViewBuilder};
use crate::sim::world::{AppId, Screen, World};

const CATALOGUE: &[(&str, &str, u32)] = &[
    ("Steel Water Bottle", "Kitchen", 1899),
    ("Bamboo Cutting Board", "Kitchen", 2450),
    ("Chef's Knife", "Kitchen", 5900),
    ("Ceramic Mug Set", "Kitchen", 3200),
    ("Cast Iron Skillet", "Kitchen", 4499),
    ("French Press", "Kitchen", 2999),
    ("Linen Throw Pillow", "Home", 2200),
    ("Scented Candle", "Home", 1450),
    ("Wool Blanket", "Home", 6900),
    ("Desk Lamp", "Office", 3999),
    ("Notebook Pack", "Office", 1200),
    ("Ergonomic Mouse", "Office", 4599),
    ("Monitor Stand", "Office", 3450),
    ("Gel Pens", "Office", 899),
    ("Garden Hose", "Garden", 3300),
    ("Pruning Shears", "Garden", 2100),
    ("Seed Starter Kit", "Garden", 1650),
    ("Watering Can", "Garden", 1999),
    ("Camping Lantern", "Outdoor", 2799),
    ("Trail Backpack", "Outdoor", 7900),
    ("Insulated Flask", "Outdoor", 2499),
    ("Picnic Blanket", "Outdoor", 3100),
    ("Hammock", "Outdoor", 5400),
    ("Steel Lunch Box", "Kitchen", 2150),
];

pub(crate) const CATEGORIES: &[&str] = &["Kitchen", "Home", "Office", "Garden", "Outdoor"];

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Product {
    pub id: u32,
    pub name: String,
    pub category: String,
    pub cents: u32,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Order {
    pub items: Vec<(u32, u32)>,
    pub name: String,
    pub address: String,
    pub city: String,
    pub zip: String,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct ShopData {
    pub products: Vec<Product>,
    pub query: String,
    pub category: Option<String>,
    /// `relevance`, `price_asc` or `price_desc`.
    pub sort: String,
    /// Quantity chosen on the product page.
    pub qty: u32,
    pub cart: Vec<(u32, u32)>,
    pub order: Option<Order>,
}

impl ShopData {
    pub(crate) fn fingerprint(&self) -> String {
        format!("{}|{:?}|{}|{}|{:?}|{}", self.query, self.category, self.sort, self.qty, self.cart, self.order.is_some())
    }

    fn get(&self, id: u32) -> Option<&Product> {
        self.products.iter().find(|p| p.id == id)
    }

    fn results(&self) -> Vec<&Product> {
        let q = self.query.trim().to_lowercase();
        let mut v: Vec<&Product> = self
            .products
            .iter()
            .filter(|p| q.is_empty() || p.name.to_lowercase().contains(&q) || q.split_whitespace().all(|w| p.name.to_lowercase().contains(w)))
            .filter(|p| self.category.as_ref().is_none_or(|c| &p.category == c))
            .collect();
        match self.sort.as_str() {
            "price_asc" => v.sort_by_key(|p| p.cents),
            "price_desc" => v.sort_by_key(|p| std::cmp::Reverse(p.cents)),
            _ => {}
        }
        v
    }
}

fn price(cents: u32) -> String {
    format!("${}.{:02}", cents / 100, cents % 100)
}

fn header(w: &World, v: &mut ViewBuilder) -> i32 {
    let c = w.layout().content;
    v.widget("shop.header", Role::Panel, "", Rect { bottom: c.top + 64, ..c });
    v.widget("shop.logo", Role::Link, "Shop", Rect::from_xywh(c.left + 24, c.top + 16, 80, 32)).click("home").font(22);
    let focused = w.focus.as_deref() == Some("shop.search");
    v.field("shop.search", w.field("shop.search"), "Search products", Rect::from_xywh(c.left + 140, c.top + 14, 560, 36), focused).submit("search");
    v.widget("shop.search_go", Role::Button, "Search", Rect::from_xywh(c.left + 708, c.top + 14, 90, 36)).tone(Tone::Primary).click("search");
    let n: u32 = w.data.shop.cart.iter().map(|(_, q)| q).sum();
    v.widget("shop.cart", Role::Link, format!("Cart ({n})"), Rect::from_xywh(c.right - 140, c.top + 18, 110, 28)).click("cart");
    c.top + 72
}

pub(crate) fn view(w: &World, v: &mut ViewBuilder, s: &Screen) {
    let c = w.layout().content;
    let d = &w.data.shop;
    let top = header(w, v);
    match s {
        Screen::ShopHome => {
            v.widget("shop.categories", Role::Text, "Shop by category", Rect::from_xywh(c.left + 24, top, 300, 28)).font(15);
            for (i, cat) in CATEGORIES.iter().enumerate() {
                v.widget(format!("cat.{cat}"), Role::Chip, *cat, Rect::from_xywh(c.left + 24 + i as i32 * 112, top + 34, 104, 32))
                    .click(format!("category:{cat}"));
            }
            v.widget("shop.featured", Role::Title, "Featured", Rect::from_xywh(c.left + 24, top + 84, 300, 30)).font(18);
            for (i, p) in d.products.iter().take(8).enumerate() {
                let (col, row) = (i as i32 % 4, i as i32 / 4);
                let x = c.left + 24 + col * 300;
                let y = top + 124 + row * 230;
                v.widget(format!("card.{}.image", p.id), Role::Image, p.category.clone(), Rect::from_xywh(x, y, 280, 150)).click(format!("product:{}", p.id));
                v.widget(format!("card.{}", p.id), Role::Link, p.name.clone(), Rect::from_xywh(x, y + 156, 280, 24)).click(format!("product:{}", p.id));
                v.widget(format!("card.{}.price", p.id), Role::Text, price(p.cents), Rect::from_xywh(x, y + 182, 120, 22)).tone(Tone::Muted);
            }
        }
        Screen::ShopResults => {
            let what = match (&d.category, d.query.is_empty()) {
                (Some(cat), true) => format!("{cat} products"),
                (Some(cat), false) => format!("Results for “{}” in {cat}", d.query),
                (None, _) => format!("Results for “{}”", d.query),
            };
            v.widget("results.title", Role::Title, what, Rect::from_xywh(c.left + 24, top, 700, 30)).font(18);
            v.widget("results.sort_label", Role::Text, "Sort:", Rect::from_xywh(c.left + 24, top + 40, 50, 30)).tone(Tone::Muted);
            for (i, (key, label)) in [("relevance", "Relevance"), ("price_asc", "Price: low to high"), ("price_desc", "Price: high to low")].iter().enumerate()
            {
                v.widget(format!("sort.{key}"), Role::Chip, *label, Rect::from_xywh(c.left + 80 + i as i32 * 170, top + 40, 160, 30))
                    .selected(d.sort == *key || (d.sort.is_empty() && *key == "relevance"))
                    .click(format!("sort:{key}"));
            }
            let list = Rect { top: top + 84, ..c };
            let rows = d.results();
            v.begin_scroll("shop.results", list, rows.len() as i32 * 64 + 8, w.scroll_of("shop.results"));
            for (i, p) in rows.iter().enumerate() {
                let y = i as i32 * 64;
                v.widget(format!("result.{}.image", p.id), Role::Image, "", Rect::from_xywh(c.left + 24, y + 6, 52, 52));
                v.widget(format!("result.{}", p.id), Role::Link, p.name.clone(), Rect::from_xywh(c.left + 92, y + 10, 420, 24))
                    .click(format!("product:{}", p.id));
                v.widget(
                    format!("result.{}.meta", p.id),
                    Role::Text,
                    format!("{} · {}", price(p.cents), p.category),
                    Rect::from_xywh(c.left + 92, y + 36, 420, 20),
                )
                .tone(Tone::Muted)
                .font(13);
            }
            if rows.is_empty() {
                v.widget("results.none", Role::Text, "No products match your search.", Rect::from_xywh(c.left + 24, 10, 500, 30)).tone(Tone::Muted);
            }
            v.end_scroll();
        }
        Screen::ShopProduct(id) => {
            let Some(p) = d.get(*id) else { return };
            v.widget("product.image", Role::Image, p.category.clone(), Rect::from_xywh(c.left + 24, top + 8, 420, 320));
            let x = c.left + 480;
            v.widget("product.name", Role::Title, p.name.clone(), Rect::from_xywh(x, top + 8, 700, 36)).font(24);
            v.widget("product.price", Role::Text, price(p.cents), Rect::from_xywh(x, top + 52, 200, 30)).font(18);
            v.widget("product.qty_label", Role::Text, "Quantity", Rect::from_xywh(x, top + 100, 100, 28)).tone(Tone::Muted);
            v.widget("qty.minus", Role::IconButton, "Decrease quantity", Rect::from_xywh(x, top + 132, 28, 28)).detail("−").click("qty_minus").font(16);
            v.widget("product.qty", Role::Text, d.qty.max(1).to_string(), Rect::from_xywh(x + 40, top + 132, 30, 28)).font(16);
            v.widget("qty.plus", Role::IconButton, "Increase quantity", Rect::from_xywh(x + 70, top + 132, 28, 28)).detail("+").click("qty_plus").font(16);
            v.widget("product.add", Role::Button, "Add to cart", Rect::from_xywh(x, top + 184, 200, 40)).tone(Tone::Primary).click(format!("add:{id}"));
            v.widget("product.desc", Role::Text, format!("A customer favourite in {}.", p.category), Rect::from_xywh(x, top + 244, 600, 24)).tone(Tone::Muted);
        }
        Screen::ShopCart => {
            v.widget("cart.title", Role::Title, "Your cart", Rect::from_xywh(c.left + 24, top, 400, 32)).font(20);
            let mut y = top + 48;
            let mut total = 0;
            for (pid, q) in &d.cart {
                let Some(p) = d.get(*pid) else { continue };
                total += p.cents * q;
                v.widget(format!("cart.{pid}"), Role::Text, p.name.clone(), Rect::from_xywh(c.left + 24, y, 400, 28));
                v.widget(format!("cart.{pid}.qty"), Role::Text, format!("× {q}"), Rect::from_xywh(c.left + 440, y, 60, 28)).tone(Tone::Muted);
                v.widget(format!("cart.{pid}.price"), Role::Text, price(p.cents * q), Rect::from_xywh(c.left + 520, y, 100, 28));
                v.widget(format!("cart.remove.{pid}"), Role::Link, "Remove", Rect::from_xywh(c.left + 640, y + 2, 64, 22))
                    .click(format!("remove:{pid}"))
                    .font(13);
                y += 32;
            }
            if d.cart.is_empty() {
                v.widget("cart.empty", Role::Text, "Your cart is empty.", Rect::from_xywh(c.left + 24, y, 400, 28)).tone(Tone::Muted);
                y += 32;
            }
            v.widget("cart.total", Role::Title, format!("Total: {}", price(total)), Rect::from_xywh(c.left + 24, y + 16, 300, 30)).font(17);
            v.widget("cart.checkout", Role::Button, "Checkout", Rect::from_xywh(c.left + 24, y + 60, 160, 40))
                .tone(Tone::Primary)
                .enabled(!d.cart.is_empty())
                .click("checkout");
        }
        Screen::ShopCheckout => {
            v.widget("checkout.title", Role::Title, "Shipping address", Rect::from_xywh(c.left + 24, top, 400, 32)).font(20);
            let mut y = top + 48;
            for (id, label) in [("checkout.name", "Full name"), ("checkout.address", "Street address"), ("checkout.city", "City"), ("checkout.zip", "ZIP code")]
            {
                v.widget(format!("{id}.label"), Role::Text, label, Rect::from_xywh(c.left + 24, y, 300, 22)).tone(Tone::Muted).font(13);
                let focused = w.focus.as_deref() == Some(id);
                v.field(id, w.field(id), label, Rect::from_xywh(c.left + 24, y + 24, 460, 36), focused);
                y += 72;
            }
            v.widget("checkout.place", Role::Button, "Place order", Rect::from_xywh(c.left + 24, y + 8, 180, 40)).tone(Tone::Primary).click("place");
        }
        Screen::ShopDone => {
            v.widget("done.title", Role::Title, "Thank you! Your order is confirmed.", Rect::from_xywh(c.left + 24, top + 20, 700, 36)).font(22);
            if let Some(o) = &d.order {
                v.widget(
                    "done.ship",
                    Role::Text,
                    format!("Shipping to {}, {}, {} {}", o.name, o.address, o.city, o.zip),
                    Rect::from_xywh(c.left + 24, top + 70, 900, 28),
                )
                .tone(Tone::Muted);
            }
            v.widget("done.continue", Role::Link, "Continue shopping", Rect::from_xywh(c.left + 24, top + 120, 200, 28)).click("home");
        }
        _ => {}
    }
}

pub(crate) fn update(w: &mut World, msg: &str) {
    let (verb, arg) = msg.split_once(':').unwrap_or((msg, ""));
    let id: u32 = arg.parse().unwrap_or(u32::MAX);
    let d = &mut w.data.shop;
    match verb {
        "home" => {
            w.stack.truncate(1);
            w.navigate(Screen::ShopHome);
        }
        "search" => {
            d.query = w.fields.get("shop.search").cloned().unwrap_or_default().trim().to_string();
            d.category = None;
            d.sort = "relevance".into();
            w.scroll.insert("shop.results".into(), 0);
            if w.screen() == &Screen::ShopResults {
                w.focus = None;
            } else {
                w.navigate(Screen::ShopResults);
            }
        }
        "category" => {
            d.category = Some(arg.to_string());
            d.query.clear();
            d.sort = "relevance".into();
            w.set_field("shop.search", "");
            w.navigate(Screen::ShopResults);
        }
        "sort" => d.sort = arg.to_string(),
        "product" => {
            d.qty = 1;
            w.navigate(Screen::ShopProduct(id));
        }
        "qty_plus" => d.qty = (d.qty.max(1) + 1).min(9),
        "qty_minus" => d.qty = d.qty.max(2) - 1,
        "add" => {
            let q = d.qty.max(1);
            match d.cart.iter_mut().find(|(p, _)| *p == id) {
                Some((_, n)) => *n += q,
                None => d.cart.push((id, q)),
            }
            w.toast("Added to cart");
        }
        "cart" => w.navigate(Screen::ShopCart),
        "remove" => d.cart.retain(|(p, _)| *p != id),
        "checkout" if !d.cart.is_empty() => w.navigate(Screen::ShopCheckout),
        "place" => {
            let f = |k: &str| w.fields.get(k).cloned().unwrap_or_default().trim().to_string();
            let order = Order {
                items: w.data.shop.cart.clone(),
                name: f("checkout.name"),
                address: f("checkout.address"),
                city: f("checkout.city"),
                zip: f("checkout.zip"),
            };
            if order.name.is_empty() || order.address.is_empty() || order.city.is_empty() || order.zip.is_empty() {
                w.toast("Please fill in every field");
                return;
            }
            w.data.shop.order = Some(order);
            w.data.shop.cart.clear();
            w.navigate(Screen::ShopDone);
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks

fn populate(w: &mut World, rng: &mut Rng) {
    let mut items: Vec<&(&str, &str, u32)> = CATALOGUE.iter().collect();
    rng.shuffle(&mut items);
    for (i, (name, cat, cents)) in items.into_iter().enumerate() {
        w.data.shop.products.push(Product { id: 100 + i as u32, name: name.to_string(), category: cat.to_string(), cents: *cents });
    }
    w.data.shop.sort = "relevance".into();
}

fn pick(w: &World, rng: &mut Rng) -> Product {
    let ps = &w.data.shop.products;
    ps[rng.below(ps.len())].clone()
}

/// Reach product `id`'s page by searching for its name.
fn to_product(w: &World, id: u32) -> Move {
    let d = &w.data.shop;
    let Some(p) = d.get(id) else { return back(w, "missing product") };
    match w.screen() {
        Screen::ShopProduct(x) if *x == id => back(w, "already here"),
        Screen::ShopResults if d.results().iter().any(|r| r.id == id) => tap(w, &format!("result.{id}"), "open the product"),
        Screen::ShopHome | Screen::ShopResults | Screen::ShopCart => {
            if w.field("shop.search") == p.name && w.focus.as_deref() == Some("shop.search") {
                return enter(w, "search").also(Accept::Press { widget: "shop.search_go".into(), kind: PressKind::Click });
            }
            fill(w, "shop.search", &p.name).unwrap_or_else(|| tap(w, "shop.search_go", "search").also(Accept::Enter))
        }
        _ => back(w, "not a page to search from; go back"),
    }
}

fn setup_add(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let p = pick(w, rng);
    let mut params = Params::default();
    params.set("target", p.id.to_string()).set("qty", "1");
    (format!("Add \"{}\" to the cart.", p.name), params)
}

fn check_add(w: &World, p: &Params) -> bool {
    let cart = &w.data.shop.cart;
    cart.len() == 1 && cart[0].0 == p.id("target") && i64::from(cart[0].1) == p.num("qty")
}

fn plan_add(w: &World, p: &Params) -> Move {
    let t = p.id("target");
    let d = &w.data.shop;
    if d.cart.iter().any(|(x, _)| *x != t) || d.cart.iter().any(|(x, q)| *x == t && i64::from(*q) != p.num("qty")) {
        // Something wrong is in the cart: open the cart and remove it.
        return match w.screen() {
            Screen::ShopCart => {
                let wrong = d.cart.iter().find(|(x, q)| *x != t || i64::from(*q) != p.num("qty")).map(|(x, _)| *x).unwrap_or(t);
                tap(w, &format!("cart.remove.{wrong}"), "remove the wrong item from the cart")
            }
            _ => tap(w, "shop.cart", "the cart holds a wrong item: open it").recovery(),
        };
    }
    match w.screen() {
        Screen::ShopProduct(x) if *x == t => {
            if i64::from(d.qty.max(1)) < p.num("qty") {
                tap(w, "qty.plus", "increase the quantity")
            } else if i64::from(d.qty.max(1)) > p.num("qty") {
                tap(w, "qty.minus", "decrease the quantity")
            } else {
                tap(w, "product.add", "add it to the cart")
            }
        }
        _ => to_product(w, t),
    }
}

fn setup_quantity(w: &mut World, rng: &mut Rng) -> (String, Params) {
    let (_, mut params) = setup_add(w, rng);
    let n = rng.range(2, 4);
    params.set("qty", n.to_string());
    let name = w.data.shop.get(params.id("target")).map(|p| p.name.clone()).unwrap_or_default();
    (format!("Add {n} units of \"{name}\" to the cart."), params)
}

fn setup_checkout(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let p = pick(w, rng);
    w.data.shop.cart.push((p.id, 1));
    let name = format!("{} {}", rng.pick(super::pools::FIRST).copied().unwrap_or("Alex"), rng.pick(super::pools::LAST).copied().unwrap_or("Smith"));
    let address = format!("{} {} Street", rng.range(2, 990), ["Oak", "Maple", "Cedar", "Elm", "Pine", "Birch"][rng.below(6)]);
    let city = ["Springfield", "Riverton", "Lakeside", "Fairview", "Greenville"][rng.below(5)].to_string();
    let zip = format!("{:05}", rng.range(10000, 99999));
    let mut params = Params::default();
    params.set("target", p.id.to_string()).set("name", name.clone()).set("address", address.clone()).set("city", city.clone()).set("zip", zip.clone());
    (format!("Your cart holds \"{}\". Check out and ship it to {name}, {address}, {city} {zip}.", p.name), params)
}

fn check_checkout(w: &World, p: &Params) -> bool {
    w.data.shop.order.as_ref().is_some_and(|o| {
        o.items.iter().any(|(x, _)| *x == p.id("target"))
            && o.name == p.get("name")
            && o.address == p.get("address")
            && o.city == p.get("city")
            && o.zip == p.get("zip")
    })
}

fn plan_checkout(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::ShopCheckout => fill(w, "checkout.name", p.get("name"))
            .or_else(|| fill(w, "checkout.address", p.get("address")))
            .or_else(|| fill(w, "checkout.city", p.get("city")))
            .or_else(|| fill(w, "checkout.zip", p.get("zip")))
            .unwrap_or_else(|| tap(w, "checkout.place", "place the order")),
        Screen::ShopCart => tap(w, "cart.checkout", "proceed to checkout"),
        Screen::ShopHome | Screen::ShopResults | Screen::ShopProduct(_) => tap(w, "shop.cart", "open the cart"),
        _ => back(w, "go back"),
    }
}

fn setup_remove(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let mut ids: Vec<u32> = w.data.shop.products.iter().map(|p| p.id).collect();
    rng.shuffle(&mut ids);
    for id in ids.iter().take(3) {
        w.data.shop.cart.push((*id, rng.range(1, 2) as u32));
    }
    let target = ids[rng.below(3)];
    let keep: Vec<String> = w.data.shop.cart.iter().filter(|(x, _)| *x != target).map(|(x, q)| format!("{x}x{q}")).collect();
    let name = w.data.shop.get(target).map(|p| p.name.clone()).unwrap_or_default();
    let mut params = Params::default();
    params.set("target", target.to_string()).set("keep", keep.join(","));
    (format!("Remove \"{name}\" from the shopping cart."), params)
}

fn check_remove(w: &World, p: &Params) -> bool {
    let now: Vec<String> = w.data.shop.cart.iter().map(|(x, q)| format!("{x}x{q}")).collect();
    now.join(",") == p.get("keep")
}

fn plan_remove(w: &World, p: &Params) -> Move {
    match w.screen() {
        Screen::ShopCart => {
            if w.data.shop.cart.iter().any(|(x, _)| *x == p.id("target")) {
                tap(w, &format!("cart.remove.{}", p.id("target")), "remove the item")
            } else {
                back(w, "a wrong item was removed; it cannot be restored here")
            }
        }
        _ => tap(w, "shop.cart", "open the cart"),
    }
}

fn setup_category(w: &mut World, rng: &mut Rng) -> (String, Params) {
    populate(w, rng);
    let cat = CATEGORIES[rng.below(CATEGORIES.len())];
    let (key, words) = if rng.chance(0.5) { ("price_asc", "from low to high") } else { ("price_desc", "from high to low") };
    let mut params = Params::default();
    params.set("category", cat).set("sort", key);
    (format!("Show the {cat} products sorted by price {words}."), params)
}

fn check_category(w: &World, p: &Params) -> bool {
    let d = &w.data.shop;
    w.screen() == &Screen::ShopResults && d.category.as_deref() == Some(p.get("category")) && d.sort == p.get("sort") && d.query.is_empty()
}

fn plan_category(w: &World, p: &Params) -> Move {
    let d = &w.data.shop;
    match w.screen() {
        Screen::ShopResults if d.category.as_deref() == Some(p.get("category")) && d.query.is_empty() => {
            tap(w, &format!("sort.{}", p.get("sort")), "sort by price")
        }
        Screen::ShopHome => tap(w, &format!("cat.{}", p.get("category")), "pick the category"),
        _ => tap(w, "shop.logo", "go to the home page to pick the category").also(Accept::Back),
    }
}

pub(crate) fn tasks() -> Vec<TaskTemplate> {
    vec![
        TaskTemplate {
            id: "shop.add_to_cart",
            app: AppId::Shop,
            title: "Add \"{product}\" to the cart.",
            budget: 11,
            setup: setup_add,
            plan: plan_add,
            check: check_add,
        },
        TaskTemplate {
            id: "shop.add_quantity",
            app: AppId::Shop,
            title: "Add {n} units of \"{product}\" to the cart.",
            budget: 13,
            setup: setup_quantity,
            plan: plan_add,
            check: check_add,
        },
        TaskTemplate {
            id: "shop.checkout",
            app: AppId::Shop,
            title: "Check out the cart and ship it to {name}, {address}, {city} {zip}.",
            budget: 17,
            setup: setup_checkout,
            plan: plan_checkout,
            check: check_checkout,
        },
        TaskTemplate {
            id: "shop.remove_from_cart",
            app: AppId::Shop,
            title: "Remove \"{product}\" from the shopping cart.",
            budget: 7,
            setup: setup_remove,
            plan: plan_remove,
            check: check_remove,
        },
        TaskTemplate {
            id: "shop.category_sort",
            app: AppId::Shop,
            title: "Show the {category} products sorted by price {direction}.",
            budget: 8,
            setup: setup_category,
            plan: plan_category,
            check: check_category,
        },
    ]
}
