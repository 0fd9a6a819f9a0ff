//! Pepper varieties the agent knows.

use serde::{Deserialize, Serialize};

/// A sweet-pepper variety: the colour a mature pepper turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "std", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Variety {
    /// Turns from green to red.
    Red,
    /// Turns from green to yellow.
    Yellow,
}

impl Variety {
    /// Both varieties, in a fixed order.
    pub const ALL: [Variety; 2] = [Variety::Red, Variety::Yellow];

    /// The lower-case name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Variety::Red => "red",
            Variety::Yellow => "yellow",
        }
    }

    /// Parses the lower-case name; `None` for anything else.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "red" => Some(Variety::Red),
            "yellow" => Some(Variety::Yellow),
            _ => None,
        }
    }
}

/// A `--variety` choice of the command-line programs: one variety or both.
#[cfg(feature = "std")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VarietyChoice {
    /// Red only.
    Red,
    /// Yellow only.
    Yellow,
    /// Both varieties.
    Both,
}

#[cfg(feature = "std")]
impl VarietyChoice {
    /// The chosen varieties, in [`Variety::ALL`]'s order.
    pub fn varieties(self) -> std::vec::Vec<Variety> {
        match self.only() {
            Some(v) => std::vec![v],
            None => Variety::ALL.to_vec(),
        }
    }

    /// The one variety chosen, `None` for both.
    pub fn only(self) -> Option<Variety> {
        match self {
            VarietyChoice::Red => Some(Variety::Red),
            VarietyChoice::Yellow => Some(Variety::Yellow),
            VarietyChoice::Both => None,
        }
    }
}

impl core::fmt::Display for Variety {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for v in Variety::ALL {
            assert_eq!(Variety::from_name(v.name()), Some(v));
        }
        assert_eq!(Variety::from_name("Red"), None);
    }
}
