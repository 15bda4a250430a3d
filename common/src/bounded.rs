//! Deserialisers for lists with a hard length bound, so that a hostile file
//! (a million rules, say) is refused at the first element past the bound,
//! in bounded time and memory, with an error that names the list.

use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};
use std::fmt;
use std::marker::PhantomData;

/// Most states a genome may have.
pub const MAX_STATES: usize = 64;
/// Most rules in one state: the most female faces any module has.
pub const MAX_RULES: usize = 5;

struct BoundedVisitor<T> {
    limit: usize,
    what: &'static str,
    marker: PhantomData<T>,
}

impl<'de, T: Deserialize<'de>> Visitor<'de> for BoundedVisitor<T> {
    type Value = Vec<T>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a list of at most {} {}", self.limit, self.what)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(self.limit));
        while let Some(item) = seq.next_element()? {
            if out.len() == self.limit {
                return Err(A::Error::custom(format!(
                    "more than {} {} (the most allowed)",
                    self.limit, self.what
                )));
            }
            out.push(item);
        }
        Ok(out)
    }
}

fn bounded<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
    d: D,
    limit: usize,
    what: &'static str,
) -> Result<Vec<T>, D::Error> {
    d.deserialize_seq(BoundedVisitor {
        limit,
        what,
        marker: PhantomData,
    })
}

pub fn states<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Vec<T>, D::Error> {
    bounded(d, MAX_STATES, "states")
}

pub fn rules<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Vec<T>, D::Error> {
    bounded(d, MAX_RULES, "rules (one per female face)")
}

pub fn interneurons<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
    d: D,
) -> Result<Vec<T>, D::Error> {
    bounded(d, crate::controller::MAX_INTERNEURONS, "interneurons")
}

pub fn targets<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Vec<T>, D::Error> {
    bounded(d, crate::controller::MAX_TARGETS, "outgoing connections")
}
