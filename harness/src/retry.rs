//! Backoff for retried calls, shared by the model client and the environment clients: full
//! jitter over a doubling ceiling, and servers' `Retry-After` honoured up to the same ceiling.

use std::sync::Mutex;
use std::time::Duration;

use crate::rng::Rng;

/// Exponential backoff with full jitter (AWS architecture blog, "Exponential Backoff And Jitter").
#[derive(Debug)]
pub struct Backoff {
    base: Duration,
    max: Duration,
    jitter: Mutex<Rng>,
}

impl Backoff {
    /// Delays start below `base`, double per retry, and never exceed `max`.
    pub fn new(base: Duration, max: Duration) -> Self {
        let seed = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(7);
        Backoff { base, max, jitter: Mutex::new(Rng::new(seed)) }
    }

    /// The wait before retry number `retry` (0-based); `after` is the server's `Retry-After`.
    pub fn delay(&self, retry: u32, after: Option<Duration>) -> Duration {
        if let Some(a) = after {
            return a.min(self.max);
        }
        let ceiling = self.base.saturating_mul(1u32 << retry.min(16)).min(self.max);
        let f = self.jitter.lock().map(|mut r| r.next_f64()).unwrap_or(0.5);
        ceiling.mul_f64(f)
    }
}

/// The longest `Retry-After` precritic takes from a server; longer (or infinite) values are capped
/// here, and the backoff's own ceiling then applies.
pub const MAX_RETRY_AFTER: Duration = Duration::from_secs(3600);

/// A `Retry-After` header as a duration: delay-seconds or an HTTP date.
pub fn retry_after(headers: &reqwest::header::HeaderMap) -> Option<Duration> {
    let v = headers.get(reqwest::header::RETRY_AFTER)?.to_str().ok()?;
    parse_retry_after(v, chrono::Utc::now())
}

/// A `Retry-After` value read at `now`: seconds (RFC 9110 says an integer; fractions are taken
/// too) or an HTTP date. Negative, NaN and unreadable values give `None`; huge and infinite ones
/// are capped at [`MAX_RETRY_AFTER`]. Never panics, whatever the server sends.
pub fn parse_retry_after(value: &str, now: chrono::DateTime<chrono::Utc>) -> Option<Duration> {
    let v = value.trim();
    if let Ok(secs) = v.parse::<f64>() {
        if secs.is_nan() || secs < 0.0 {
            return None;
        }
        return Some(if secs >= MAX_RETRY_AFTER.as_secs_f64() { MAX_RETRY_AFTER } else { Duration::from_secs_f64(secs) });
    }
    let when = chrono::DateTime::parse_from_rfc2822(v).ok()?;
    let delta = when.with_timezone(&chrono::Utc) - now;
    Some(delta.to_std().map(|d| d.min(MAX_RETRY_AFTER)).unwrap_or(Duration::ZERO))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_stay_under_a_doubling_ceiling_and_honour_retry_after() {
        let b = Backoff::new(Duration::from_millis(100), Duration::from_secs(1));
        for retry in 0..6 {
            let ceiling = Duration::from_millis(100 * (1 << retry)).min(Duration::from_secs(1));
            assert!(b.delay(retry, None) <= ceiling);
        }
        assert_eq!(b.delay(0, Some(Duration::from_secs(30))), Duration::from_secs(1));
        let mut h = reqwest::header::HeaderMap::new();
        h.insert(reqwest::header::RETRY_AFTER, "2".parse().unwrap());
        assert_eq!(retry_after(&h), Some(Duration::from_secs(2)));
    }

    #[test]
    fn absurd_retry_after_values_are_capped_or_ignored() {
        let now = chrono::Utc::now();
        for capped in ["inf", "+inf", "infinity", "1e400", "1e30", "99999999999"] {
            assert_eq!(parse_retry_after(capped, now), Some(MAX_RETRY_AFTER), "{capped}");
        }
        for ignored in ["nan", "-1", "-inf", "soon", "", "1.5.2"] {
            assert_eq!(parse_retry_after(ignored, now), None, "{ignored}");
        }
        assert_eq!(parse_retry_after(" 0.25 ", now), Some(Duration::from_millis(250)));
        assert_eq!(parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT", now), Some(Duration::ZERO), "a date in the past");
        assert_eq!(parse_retry_after("Fri, 31 Dec 9999 23:59:59 GMT", now), Some(MAX_RETRY_AFTER));
    }
}
