//! `--variety` on the command lines: one variety, or both.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use pepper_core::Variety;

/// A `--variety` choice of the command-line programs: one variety or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VarietyChoice {
    /// Red only.
    Red,
    /// Yellow only.
    Yellow,
    /// Both varieties.
    Both,
}

impl VarietyChoice {
    /// The chosen varieties, in [`Variety::ALL`]'s order.
    pub fn varieties(self) -> Vec<Variety> {
        match self.only() {
            Some(v) => vec![v],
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

/// A clap parser of one [`Variety`] by name, listing the names in `--help`.
pub fn variety_parser() -> impl TypedValueParser<Value = Variety> {
    PossibleValuesParser::new(Variety::ALL.map(Variety::name)).try_map(|name| name.parse())
}
