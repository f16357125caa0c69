//! Changes to and from the tuning wire (`seat_protocol::tuning`): one encoding for the
//! client (`bridge set`, the TUI) and the server (the `controller` binary).

use super::{Applied, ChangeError, PARAMS, Param, ParamChange, ParamValue, TunedLaw};
use seat_protocol::tuning::{
    LawEvent, MAX_CHANGES, N_PARAMS, REASON_LEN, SOURCE_LEN, TUNE_APPLIED, TUNE_REFUSED,
    TuneRequest, TuneResponse, get_text, put_text,
};

/// The request for `changes` from `source`; more than [`MAX_CHANGES`] is refused.
pub fn encode_request(changes: &[ParamChange], source: &str) -> Result<TuneRequest, ChangeError> {
    if changes.len() > MAX_CHANGES {
        return Err(ChangeError {
            name: "changes".into(),
            value: changes.len().to_string(),
            allowed: format!("at most {MAX_CHANGES} in one request"),
        });
    }
    let mut r = TuneRequest {
        n: changes.len() as u32,
        source: put_text::<SOURCE_LEN>(source),
        ..TuneRequest::default()
    };
    for (i, c) in changes.iter().enumerate() {
        r.params[i] = c.param.code();
        r.values[i] = c.value.to_f64();
    }
    Ok(r)
}

/// The changes a request asks for, each checked ([`ParamChange::check`]); the error
/// carries the index of the first bad one.
pub fn decode_request(r: &TuneRequest) -> Result<Vec<ParamChange>, (usize, ChangeError)> {
    let n = r.n as usize;
    if n > MAX_CHANGES {
        let e = ChangeError {
            name: "changes".into(),
            value: n.to_string(),
            allowed: format!("at most {MAX_CHANGES} in one request"),
        };
        return Err((0, e));
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let v = r.values[i];
        let Some(param) = Param::from_code(r.params[i]) else {
            let e = ChangeError {
                name: format!("parameter code {}", r.params[i]),
                value: format!("{v}"),
                allowed: format!("codes 0..{}", PARAMS.len()),
            };
            return Err((i, e));
        };
        let Some(value) = ParamValue::from_f64(param, v) else {
            let e = ChangeError {
                name: param.short().into(),
                value: format!("{v}"),
                allowed: "must be active (1) or passive (0)".into(),
            };
            return Err((i, e));
        };
        let c = ParamChange { param, value };
        c.check().map_err(|e| (i, e))?;
        out.push(c);
    }
    Ok(out)
}

/// Who sent a request.
pub fn request_source(r: &TuneRequest) -> String {
    get_text(&r.source)
}

fn state_of(law: &TunedLaw) -> [f64; N_PARAMS] {
    let mut s = [0.0; N_PARAMS];
    for (i, p) in PARAMS.iter().enumerate() {
        s[i] = law.value(*p).to_f64();
    }
    s
}

/// The answer: applied at `tick` (`result` Ok), or refused (the request echoed).
pub fn encode_response(
    tick: u64,
    law: &TunedLaw,
    req: &TuneRequest,
    result: Result<&[Applied], &(usize, ChangeError)>,
) -> TuneResponse {
    let mut r = TuneResponse {
        tick,
        state: state_of(law),
        ..TuneResponse::default()
    };
    match result {
        Ok(done) => {
            r.status = TUNE_APPLIED;
            r.n = done.len() as u32;
            for (i, a) in done.iter().enumerate() {
                r.params[i] = a.param.code();
                r.old[i] = a.old.to_f64();
                r.new[i] = a.new.to_f64();
            }
        }
        Err((idx, e)) => {
            r.status = TUNE_REFUSED;
            r.n = req.n.min(MAX_CHANGES as u32);
            r.refused_index = *idx as u32;
            r.params = req.params;
            r.new = req.values;
            r.reason = put_text::<REASON_LEN>(&e.to_string());
        }
    }
    r
}

/// The law's state an answer reports (None: a parameter value that cannot be).
pub fn response_state(r: &TuneResponse, params: crate::LawParams) -> Option<TunedLaw> {
    let mut law = TunedLaw::new(params, seat_protocol::config::Control::Active);
    let changes: Option<Vec<ParamChange>> = PARAMS
        .iter()
        .zip(r.state)
        .map(|(p, v)| ParamValue::from_f64(*p, v).map(|value| ParamChange { param: *p, value }))
        .collect();
    law.apply(&changes?).ok()?;
    Some(law)
}

/// The events announcing `done` at `tick` from `source` (`seq` 0: the publisher numbers them).
pub fn law_events(tick: u64, done: &[Applied], source: &str) -> Vec<LawEvent> {
    done.iter()
        .map(|a| LawEvent {
            seq: 0,
            tick,
            param: a.param.code(),
            protocol_version: seat_protocol::PROTOCOL_VERSION,
            old: a.old.to_f64(),
            new: a.new.to_f64(),
            source: put_text::<SOURCE_LEN>(source),
        })
        .collect()
}

/// A change announced on the wire, back as the law's types (None: an unknown code).
pub fn applied_of(e: &LawEvent) -> Option<Applied> {
    let param = Param::from_code(e.param)?;
    Some(Applied {
        param,
        old: ParamValue::from_f64(param, e.old)?,
        new: ParamValue::from_f64(param, e.new)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LawParams;
    use seat_protocol::config::Control;

    #[test]
    fn requests_and_answers_round_trip() {
        let cs = vec![
            ParamChange::parse("K1=0.6").unwrap(),
            ParamChange::parse("control=passive").unwrap(),
        ];
        let req = encode_request(&cs, "bridge set").unwrap();
        assert_eq!(decode_request(&req).unwrap(), cs);
        assert_eq!(request_source(&req), "bridge set");
        let mut law = TunedLaw::new(LawParams::default(), Control::Active);
        let done = law.apply(&cs).unwrap();
        let resp = encode_response(42, &law, &req, Ok(&done));
        assert_eq!(resp.tick, 42);
        assert_eq!(response_state(&resp, LawParams::default()), Some(law));
        let ev = law_events(42, &done, "tui");
        assert_eq!(applied_of(&ev[0]), Some(done[0]));
        // A value out of range on the wire is caught by the server's decode.
        let mut bad = req;
        bad.values[0] = f64::INFINITY;
        let (i, e) = decode_request(&bad).unwrap_err();
        assert_eq!(i, 0);
        assert!(e.to_string().starts_with("K1 = inf"), "{e}");
    }
}
