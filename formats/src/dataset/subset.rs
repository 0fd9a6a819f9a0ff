//! A subset of another dataset's shots (tests, quick runs, per-variety work).

use super::{DatasetError, DatasetSource, ShotLabel, View};

/// The shots of `inner` that a filter keeps, in `inner`'s order.
pub struct Subset<S> {
    inner: S,
    labels: Vec<ShotLabel>,
    what: String,
}

impl<S: DatasetSource> Subset<S> {
    /// Keeps the shots for which `keep` is true; `what` describes the filter.
    pub fn new(inner: S, what: &str, keep: impl Fn(&ShotLabel) -> bool) -> Self {
        let labels = inner.labels().iter().filter(|s| keep(s)).copied().collect();
        Subset {
            what: format!("{} ({what})", inner.describe()),
            inner,
            labels,
        }
    }

    /// Keeps at most `n` shots of each (variety, class, split) in `inner`'s order.
    pub fn first_per_class(inner: S, n: usize) -> Self {
        let mut kept: Vec<ShotLabel> = Vec::new();
        for s in inner.labels() {
            let same = kept
                .iter()
                .filter(|k| k.variety == s.variety && k.class == s.class && k.split == s.split)
                .count();
            if same < n {
                kept.push(*s);
            }
        }
        Subset {
            what: format!("{} (first {n} per class and split)", inner.describe()),
            inner,
            labels: kept,
        }
    }
}

impl<S: DatasetSource> DatasetSource for Subset<S> {
    fn describe(&self) -> String {
        self.what.clone()
    }

    fn labels(&self) -> &[ShotLabel] {
        &self.labels
    }

    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError> {
        self.inner.load_view(shot, viewpoint)
    }

    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        self.inner.target_centre(shot)
    }
}

impl DatasetSource for Box<dyn DatasetSource> {
    fn describe(&self) -> String {
        self.as_ref().describe()
    }

    fn labels(&self) -> &[ShotLabel] {
        self.as_ref().labels()
    }

    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError> {
        self.as_ref().load_view(shot, viewpoint)
    }

    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        self.as_ref().target_centre(shot)
    }
}

impl<T: DatasetSource + ?Sized> DatasetSource for &T {
    fn describe(&self) -> String {
        (**self).describe()
    }

    fn labels(&self) -> &[ShotLabel] {
        (**self).labels()
    }

    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError> {
        (**self).load_view(shot, viewpoint)
    }

    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        (**self).target_centre(shot)
    }
}
