//! The measurement side of the in-process engines (REFERENCE §5): what turns the
//! controller's input (x(k), or y(k) with an estimator) and the measured disturbance
//! v(k) into the state part `(x̂, d̂, v)` of the QP parameter θ.
//!
//! With an estimator this runs `kernel::estimator` — the routine every generated
//! controller runs — on the baked filter, so the in-process engines see the estimate
//! the generated code computes (bit for bit in the scalar of the engine). Without one,
//! x passes through (followed by v when there are measured disturbances).

use crate::bake::BakedFilter;
use crate::kernel::{f32k, f64k};

macro_rules! frontend {
    ($(#[$doc:meta])* $name:ident, $real:ty, $k:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name {
            /// The filter: `edims`, its real data, its real work, `started`.
            filter: Option<(Vec<usize>, [Vec<$real>; 7], [Vec<$real>; 4], Vec<usize>)>,
            /// v(k) as set before the step (zeros at start).
            v: Vec<$real>,
        }

        impl $name {
            /// x passes through (with `nv` measured disturbances appended).
            pub fn passthrough(nv: usize) -> Self {
                $name {
                    filter: None,
                    v: vec![0.0; nv],
                }
            }

            /// The frontend of a controller with the baked `filter` (or none) and `nv`
            /// measured disturbances; the filter starts at [x0; 0].
            pub fn new(filter: Option<&BakedFilter>, nv: usize) -> Self {
                let Some(f) = filter else {
                    return Self::passthrough(nv);
                };
                let find = |name: &str| -> Vec<$real> {
                    f.real(name)
                        .map(|v| v.iter().map(|x| *x as $real).collect())
                        .unwrap_or_default()
                };
                let reals = ["est_a", "est_b", "est_bv", "est_c", "est_dv", "est_l", "est_z0"]
                    .map(find);
                let len = |name: &str| {
                    f.work_reals.iter().find(|w| w.name == name).map_or(0, |w| w.len)
                };
                let work = ["zhat", "zpred", "innov", "v_last"].map(|n| vec![0.0 as $real; len(n)]);
                let mut me = $name {
                    filter: Some((f.edims.clone(), reals, work, vec![0usize; 1])),
                    v: vec![0.0; nv],
                };
                me.reset();
                me
            }

            fn run<T>(&mut self, f: impl FnOnce(&$k::EstData, &mut $k::EstWork) -> T) -> Option<T> {
                let (edims, reals, work, started) = self.filter.as_mut()?;
                let [est_a, est_b, est_bv, est_c, est_dv, est_l, est_z0] = &*reals;
                let data = $k::EstData {
                    edims,
                    est_a,
                    est_b,
                    est_bv,
                    est_c,
                    est_dv,
                    est_l,
                    est_z0,
                };
                let [zhat, zpred, innov, v_last] = work;
                let mut w = $k::EstWork {
                    zhat,
                    zpred,
                    innov,
                    v_last,
                    started,
                };
                Some(f(&data, &mut w))
            }

            /// Back to the start: the estimate [x0; 0], v = 0.
            pub fn reset(&mut self) {
                self.v.iter_mut().for_each(|v| *v = 0.0);
                self.run(|d, w| $k::est_init(d, w));
            }

            /// Whether an estimator runs (then the measurement is y(k)).
            pub fn has_estimator(&self) -> bool {
                self.filter.is_some()
            }

            /// v(k) for the next step (ignored when the length does not fit).
            pub fn set_measured(&mut self, v: &[$real]) {
                if v.len() == self.v.len() {
                    self.v.copy_from_slice(v);
                }
            }

            /// The state part of θ for the measurement `meas` and the controller's
            /// u(k-1): with an estimator the filter steps (a refused update — a
            /// non-finite y, v or u(k-1) — gives NaN, which the QP engines report as a
            /// non-finite input), else `meas` followed by v.
            pub fn state_part(&mut self, meas: &[$real], u_prev: &[$real]) -> Vec<$real> {
                let v = self.v.clone();
                if self.filter.is_none() {
                    return meas.iter().chain(v.iter()).copied().collect();
                }
                let out = self.run(|d, w| {
                    let na = w.zhat.len();
                    let mut out = vec![0.0 as $real; na + v.len()];
                    if $k::est_update(d, w, meas, u_prev, &v) {
                        $k::est_state_part(w, &v, &mut out);
                    } else {
                        out.iter_mut().for_each(|o| *o = <$real>::NAN);
                    }
                    out
                });
                out.unwrap_or_default()
            }

            /// The current estimate [x̂; d̂] (None without an estimator).
            pub fn estimate(&self) -> Option<Vec<$real>> {
                self.filter.as_ref().map(|(_, _, work, _)| work[0].clone())
            }
        }
    };
}

frontend!(
    /// The measurement side in f64 (the reference engine and the f64 baked engine).
    Frontend,
    f64,
    f64k
);
frontend!(
    /// The measurement side in f32 (the f32 baked engine).
    FrontendF32,
    f32,
    f32k
);
