// magbench calibration certificate, template for certificate-v2 (and v1: a certificate
// without a "temperature" section, or with it null, has no temperature pages; one
// without the optional "field_variation" section no reference magnetometer lines).
//
// A lab restyles its certificate by copying this file and pointing its bench file at the
// copy ([certificate] template = "..."). The data arrive as `sys.inputs.cert`: the
// certificate JSON with every number already written as the string the certificate must
// show (formatted once, in Python), so a template never rounds anything itself. Plots
// convert those strings back with float().

#let C = json(bytes(sys.inputs.at("cert")))
#let V = C.verification
#let R = C.results
#let TM = C.at("temperature", default: none)
#let FV = C.at("field_variation", default: none)
#let dash = "—"
#let s(x) = if x == none { dash } else { x }
#let f(x) = if x == none { none } else { float(x) }
#let ink = rgb("#1f3a5f")
#let pass-col = rgb("#1b7f3b")
#let fail-col = rgb("#b3261e")
#let before-col = rgb("#c77800")
#let after-col = rgb("#1f5fa8")
#let grid-col = luma(215)

#set document(title: "Calibration certificate " + C.certificate.number, author: C.lab.name)
#set text(font: "Libertinus Serif", size: 9pt, lang: "en")
#set par(justify: false, leading: 0.55em)
#set page(
  paper: "a4",
  margin: (top: 26mm, bottom: 22mm, x: 18mm),
  header: context [
    #set text(size: 8.5pt)
    #grid(columns: (1fr, auto), align: (left + bottom, right + bottom),
      [*#C.lab.name* \ #text(fill: luma(90))[#C.lab.address]],
      [Calibration certificate \ *#C.certificate.number*])
    #v(-4pt)
    #line(length: 100%, stroke: 0.6pt + ink)
  ],
  footer: context [
    #set text(size: 7.5pt, fill: luma(70))
    #line(length: 100%, stroke: 0.4pt + luma(160))
    #v(-3pt)
    #grid(columns: (auto, 1fr, auto), align: (left, center, right),
      [Certificate #C.certificate.number],
      [Content SHA-256 #C.digests.content],
      [Page #counter(page).display() of #counter(page).final().first()])
    #text(size: 6.5pt)[This certificate may not be reproduced other than in full without the
      written approval of the issuing laboratory. The results relate only to the item calibrated.]
  ],
)
#show heading.where(level: 1): it => block(above: 0.9em, below: 0.45em)[
  #set text(size: 10.5pt, fill: ink, weight: "bold")
  #it.body
]
#set table(stroke: 0.4pt + luma(150), inset: (x: 4pt, y: 2.6pt))
#let hdr(..cells) = table.header(..cells.pos().map(c => strong(c)))
#let unit(u) = u.replace("^2", "²").replace("^3", "³")

#let kv(..pairs) = grid(
  columns: (38mm, 1fr), row-gutter: 4.4pt,
  ..pairs.pos().map(((k, v)) => (text(fill: luma(70))[#k], v)).flatten(),
)

// ---------------------------------------------------------------- plots, drawn in typst
#let nice-step(span, n) = {
  let raw = span / n
  let mag = calc.pow(10.0, calc.floor(calc.log(raw, base: 10)))
  let q = raw / mag
  (if q <= 1 { 1 } else if q <= 2 { 2 } else if q <= 5 { 5 } else { 10 }) * mag
}
#let tick-label(v, step) = {
  let d = calc.max(0, -calc.floor(calc.log(step, base: 10)))
  let r = calc.round(v, digits: d)
  if calc.abs(r) < step / 1000 { r = 0 }
  str(r)
}

// series: array of dictionaries (name, color, ys: array of float or none, kind: "line"|"bar")
#let chart(title: "", unit: "", series: (), band: none, wd: 80mm, ht: 42mm,
  xlabel: "verification attitude") = {
  let vals = series.map(x => x.ys).flatten().filter(v => v != none)
  if band != none { vals += (band, -band) }
  if vals.len() == 0 { vals = (0.0, 1.0) }
  let lo = calc.min(0.0, ..vals)
  let hi = calc.max(0.0, ..vals)
  if hi - lo == 0 { hi = lo + 1.0 }
  let step = nice-step(hi - lo, 4)
  let y0 = calc.floor(lo / step + 1e-9) * step
  let y1 = calc.ceil(hi / step - 1e-9) * step
  let n = calc.max(1, ..series.map(x => x.ys.len()))
  let X(i) = wd * (i + 0.5) / n
  let Y(v) = ht * (1 - (v - y0) / (y1 - y0))
  let body = {
    // grid and y tick labels
    let k = 0
    while y0 + k * step <= y1 + step * 1e-6 {
      let v = y0 + k * step
      place(line(start: (0pt, Y(v)), end: (wd, Y(v)),
        stroke: if calc.abs(v) < step / 1000 { 0.6pt + luma(90) } else { 0.3pt + grid-col }))
      place(dx: -1.5mm - 14mm, dy: Y(v) - 1.1mm,
        box(width: 14mm, align(right, text(size: 6pt, tick-label(v, step)))))
      k += 1
    }
    if band != none {
      for b in (band, -band) {
        place(line(start: (0pt, Y(b)), end: (wd, Y(b)), stroke: (paint: fail-col, thickness: 0.6pt, dash: "dashed")))
      }
    }
    let m = series.len()
    for (j, sr) in series.enumerate() {
      if sr.kind == "bar" {
        let bw = wd / n * 0.8 / m
        for (i, v) in sr.ys.enumerate() {
          if v != none {
            let x = X(i) - wd / n * 0.4 + j * bw
            let top = calc.min(Y(v), Y(0.0))
            place(dx: x, dy: top, rect(width: bw, height: calc.abs(Y(v) - Y(0.0)), fill: sr.color, stroke: none))
          }
        }
      } else {
        let pts = sr.ys.enumerate().filter(((i, v)) => v != none).map(((i, v)) => (X(i), Y(v)))
        if pts.len() > 1 {
          place(curve(stroke: 0.7pt + sr.color, curve.move(pts.first()), ..pts.slice(1).map(p => curve.line(p))))
        }
        for p in pts { place(dx: p.at(0) - 1.1pt, dy: p.at(1) - 1.1pt, circle(radius: 1.1pt, fill: sr.color)) }
      }
    }
    place(rect(width: wd, height: ht, stroke: 0.5pt + luma(120)))
  }
  block(breakable: false)[
    #text(size: 8pt, weight: "bold")[#title] #text(size: 7pt)[(#unit)]
    #v(-2pt)
    #pad(left: 15mm)[#box(width: wd, height: ht, body)]
    #v(-2pt)
    #pad(left: 15mm)[#text(size: 6.5pt)[#xlabel 1 … #n
      #h(1fr)
      #for sr in series [#box(rect(width: 6pt, height: 4pt, fill: sr.color, stroke: none)) #sr.name #h(6pt)]
      #if band != none [#box(line(length: 8pt, stroke: (paint: fail-col, thickness: 0.6pt, dash: "dashed"))) tolerance]]]
  ]
}

// numeric x axis (probe temperature): series of (name, color, kind: "line"|"points", xs, ys);
// band: (xs, lo, hi) drawn as a shaded area (the U interval of a curve)
#let xychart(title: "", unit: "", series: (), band: none, wd: 38mm, ht: 20mm,
  xlabel: "probe temperature / °C", legend: true) = {
  let xs = series.map(x => x.xs).flatten()
  let ys = series.map(x => x.ys).flatten().filter(v => v != none)
  if band != none { xs += band.xs; ys += band.lo + band.hi }
  if ys.len() == 0 { ys = (0.0, 1.0) }
  let x0 = calc.min(..xs)
  let x1 = calc.max(..xs)
  if x1 - x0 == 0 { x1 = x0 + 1.0 }
  // a margin, so that a point at the first or last plateau is not cut by the frame
  let margin = (x1 - x0) * 0.04
  x0 = x0 - margin
  x1 = x1 + margin
  let lo = calc.min(..ys)
  let hi = calc.max(..ys)
  if hi - lo == 0 { hi = lo + calc.max(calc.abs(lo) * 1e-6, 1e-12); lo = lo - (hi - lo) }
  let step = nice-step(hi - lo, 3)
  let y0 = calc.floor(lo / step + 1e-9) * step
  let y1 = calc.ceil(hi / step - 1e-9) * step
  if y1 - y0 == 0 { y1 = y0 + step }
  let xstep = nice-step(x1 - x0, 3)
  let X(v) = wd * (v - x0) / (x1 - x0)
  let Y(v) = ht * (1 - (v - y0) / (y1 - y0))
  let body = {
    let k = 0
    while y0 + k * step <= y1 + step * 1e-6 {
      let v = y0 + k * step
      place(line(start: (0pt, Y(v)), end: (wd, Y(v)), stroke: 0.3pt + grid-col))
      place(dx: -1.2mm - 14mm, dy: Y(v) - 1.0mm,
        box(width: 14mm, align(right, text(size: 5.5pt, tick-label(v, step)))))
      k += 1
    }
    let k = calc.ceil(x0 / xstep - 1e-9)
    while k * xstep <= x1 + xstep * 1e-6 {
      let v = k * xstep
      place(line(start: (X(v), 0pt), end: (X(v), ht), stroke: 0.3pt + grid-col))
      place(dx: X(v) - 5mm, dy: ht + 0.6mm, box(width: 10mm, align(center, text(size: 5.5pt, tick-label(v, xstep)))))
      k += 1
    }
    if band != none {
      let up = band.xs.zip(band.hi).map(((x, y)) => (X(x), Y(y)))
      let down = band.xs.zip(band.lo).rev().map(((x, y)) => (X(x), Y(y)))
      let pts = up + down
      place(curve(fill: after-col.lighten(80%), stroke: none, curve.move(pts.first()),
        ..pts.slice(1).map(p => curve.line(p)), curve.close()))
    }
    for sr in series {
      let pts = sr.xs.zip(sr.ys).filter(((x, y)) => y != none).map(((x, y)) => (X(x), Y(y)))
      if sr.kind == "line" and pts.len() > 1 {
        place(curve(stroke: 0.7pt + sr.color, curve.move(pts.first()), ..pts.slice(1).map(p => curve.line(p))))
      } else {
        for p in pts { place(dx: p.at(0) - 1.3pt, dy: p.at(1) - 1.3pt, rect(width: 2.6pt, height: 2.6pt, fill: sr.color, stroke: none)) }
      }
    }
    place(rect(width: wd, height: ht, stroke: 0.5pt + luma(120)))
  }
  block(breakable: false)[
    #text(size: 7pt, weight: "bold")[#title] #text(size: 6pt)[(#unit)]
    #v(-3pt)
    #pad(left: 13mm, bottom: 3.2mm)[#box(width: wd, height: ht, body)]
    #if legend [
      #v(-3pt)
      #pad(left: 13mm)[#text(size: 5.5pt)[#xlabel #h(1fr)
        #for sr in series [#box(rect(width: 5pt, height: 3.5pt, fill: sr.color, stroke: none)) #sr.name #h(4pt)]]]
    ]
  ]
}

// ---------------------------------------------------------------- page 1: identification
#align(center)[
  #text(size: 17pt, weight: "bold", fill: ink)[Calibration Certificate]
  #v(-6pt)
  #text(size: 10pt)[Triaxial magnetometer and accelerometer of a borehole inclinometer probe]
]
#v(2pt)
#grid(columns: (1fr, 1fr), column-gutter: 8mm,
  kv(
    ([Certificate number], [*#C.certificate.number*]),
    ([Date of issue], C.certificate.issued),
    ([Session], text(font: "DejaVu Sans Mono", size: 7pt, C.certificate.session)),
    ([Fit revision], C.certificate.fit_revision),
    ..if C.certificate.replaces.len() > 0 { (([Replaces], C.certificate.replaces.join(", ")),) },
    ..if "accreditation" in C.lab { (([Accreditation], C.lab.accreditation),) },
    ([Bench], [#C.bench.id#if "location" in C.bench [, #C.bench.location]]),
  ),
  kv(
    ([Customer], [#C.customer.name#if "address" in C.customer [ \ #C.customer.address]]),
    ..if "order" in C.customer { (([Order], C.customer.order),) },
    ([Item], [#C.item.model]),
    ([Serial number], [*#C.item.serial*]),
    ([Firmware], C.item.firmware),
    ([Calibration run], [#C.dates.run_start \ to #C.dates.run_end]),
  ),
)

= Method
#kv(
  ([Procedure], [#C.procedure.name#if "version" in C.procedure [ (version #C.procedure.version)]]),
  ([Procedure SHA-256], text(font: "DejaVu Sans Mono", size: 7pt, C.procedure.sha256)),
  ([Principle], [The probe is stepped through prescribed attitudes (azimuth α, zenith angle θ,
    toolface φ) on a non-magnetic three-axis turntable; the averaged readings are compared with the
    reference field and gravity rotated into the case frame, and the misalignments, sensitivities
    and offsets of each triad are fitted by least squares. The tool applies *v = M (raw − o)*.
    #if "method" in C.procedure [ #C.procedure.method]]),
)

= Conditions
#kv(
  ([Probe temperature], [#s(C.conditions.temperature_c.min) °C to #s(C.conditions.temperature_c.max) °C (probe's own sensor, during the run)]),
  ([Local field], [T = #C.conditions.local_field.total_nt nT, dip = #C.conditions.local_field.dip_deg° \ #C.conditions.local_field.method]),
  ([Local gravity], [#C.conditions.gravity_m_s2 m/s²]),
  ..if FV != none {(
    ([Field variation], [range during the run (reference magnetometer, #FV.record.n_frames frames, #FV.record.start to #FV.record.end): north #FV.range_nt.north nT, east #FV.range_nt.east nT, down #FV.range_nt.down nT, total field #FV.range_nt.total nT; largest rate #FV.max_rate_nt_per_s nT/s (limit #FV.rate_limit_nt_per_s nT/s)]),
    ([Clock offset], [reference clock to host clock: #FV.clock.offset_s s (estimated from #if FV.clock.source == "status" [the recorder's line status] else [the stored frames' arrival times]; frame period #FV.clock.frame_period_s s)]),
    ([Disturbed readings], [#FV.disturbed.n_readings reading(s) taken while the field changed faster than #FV.rate_limit_nt_per_s nT/s#if FV.disturbed.n_readings != "0" [ (section Field disturbances)]]),
  )} else { () },
)

= References and traceability
#{
  let tt = C.traceability.turntable
  let fr = C.traceability.field_reference
  let gm = C.traceability.geomagnetic_model
  kv(
    ([Turntable], [#tt.model#if "serial" in tt [, s/n #tt.serial]; axis accuracy ±#tt.axis_accuracy_deg°#if "calibration" in tt [ \ #tt.calibration]]),
    ([Field reference], [#fr.description#if "calibration" in fr [ \ #fr.calibration]]),
    ([Geomagnetic model], [#gm.name version #gm.version#if gm.total_nt != none [: T = #gm.total_nt nT, dip = #s(gm.dip_deg)°]#if gm.latitude_deg != none [ at #gm.latitude_deg° N, #gm.longitude_deg° E]#if "date" in gm [, #gm.date] (used as a check of the local field, not as the north reference)]),
    ..if FV != none {
      let rm = FV.reference_magnetometer
      (
        ([Reference magnetometer], [#rm.model#if rm.serial != "" [, s/n #rm.serial]#if rm.firmware != "" [, firmware #rm.firmware]; axes x, y, z toward #rm.axes.join(", ") \ profile #rm.profile]),
        ([Field model], [#FV.field_model.choice: #FV.field_model.text#if FV.field_model.floated.len() > 0 [; #FV.field_model.floated.join(" and ") floated in #FV.field_model.n_blocks blocks]; variation measured from the #FV.field_model.origin]),
      )
    } else { () },
  )
}

= Statement of conformity
#{
  let ok = V.verdict == "PASS"
  let sp = V.specification
  block(width: 100%, inset: 7pt, stroke: 1.2pt + (if ok { pass-col } else { fail-col }), radius: 2pt)[
    #grid(columns: (auto, 1fr), column-gutter: 8pt, align: horizon,
      text(size: 20pt, weight: "bold", fill: if ok { pass-col } else { fail-col }, V.verdict),
      [Specification: #sp.model, #sp.source: azimuth ±#sp.azimuth_deg°, zenith angle ±#sp.zenith_deg°,
       toolface ±#sp.toolface_deg°; field QC: total field ±#sp.total_field_nt nT, dip ±#sp.dip_deg°. \
       Decision rule: #V.decision_rule.name.])
    #text(size: 8pt)[#V.decision_rule.text]
    #if not ok [
      #v(2pt)
      *Why FAIL:*
      #for r in V.reasons [- #r]
    ]
  ]
}

// ---------------------------------------------------------------- page 2: results
= Verification summary (after-correction errors decide; |T| and dip are the bench's field QC)
#{
  let S = V.summary
  let sp = V.specification
  let rows = (
    ("azimuth", [azimuth error / °], sp.azimuth_deg),
    ("zenith", [zenith-angle error / °], sp.zenith_deg),
    ("toolface", [toolface error / °], sp.toolface_deg),
    ("total_field", [total-field error / nT], sp.total_field_nt),
    ("dip", [dip error / °], sp.dip_deg),
  )
  table(columns: (auto, 1fr, 1fr, 1fr, 1fr, 1fr), align: (left, right, right, right, right, right),
    hdr[][before: RMS][before: max][after: RMS][after: max][tolerance],
    ..rows.map(((k, label, t)) => (
      label, s(S.before.at(k).rms), s(S.before.at(k).max),
      s(S.after.at(k).rms), strong(s(S.after.at(k).max)), [±#t],
    )).flatten(),
  )
}
#v(2mm)
#block(breakable: false, grid(columns: (1fr, 1fr), column-gutter: 12mm,
  [Calibrated by (operator) \ #v(7mm) #line(length: 90%, stroke: 0.5pt) #C.people.operator],
  [Authorised by \ #v(7mm) #line(length: 90%, stroke: 0.5pt) #C.people.authoriser, #C.certificate.issued],
))

#pagebreak()
= Results: correction coefficients
#if TM != none [*This calibration is valid over temperature:* the coefficients below are those at T#sub[ref] = #TM.t_ref_c °C; from #TM.valid_c.min °C to #TM.valid_c.max °C the tool applies the temperature model (section Temperature model).

]#let triad-block(name, T) = [
  #text(weight: "bold")[#name] (corrected unit #unit(T.unit), raw unit #unit(T.raw_unit); fit residual RMS #T.residual_rms #unit(T.unit))
  #v(-2pt)
  #grid(columns: (1fr, 1fr), column-gutter: 6mm,
    table(columns: (auto, 1fr, 1fr), align: (left, right, right),
      hdr[Misalignment][angle / °][U (k=2) / °],
      ..T.misalignment_deg.map(m => (m.name, m.value, m.u_k2)).flatten()),
    table(columns: (auto, 1fr, 1fr), align: (left, right, right),
      hdr[Axis][value][U (k=2)],
      ..T.sensitivity.map(m => ([sensitivity #m.axis], m.value, m.u_k2)).flatten(),
      ..T.offset.map(m => ([offset #m.axis / #unit(T.raw_unit)], m.value, m.u_k2)).flatten()),
  )
  #v(-2pt)
  #grid(columns: (auto, auto), column-gutter: 8mm,
    [Correction matrix *M* \
     #table(columns: 3, align: right, stroke: 0.4pt + luma(150),
       ..T.matrix.flatten().map(x => text(font: "DejaVu Sans Mono", size: 8pt, x)))],
    [Offset *o* / #unit(T.raw_unit) \
     #table(columns: 1, align: right, stroke: 0.4pt + luma(150),
       ..T.offset_vector.map(x => text(font: "DejaVu Sans Mono", size: 8pt, x)))],
  )
]
#{
  let F = C.fit
  [Fitted from #F.n_readings readings at #F.n_attitudes attitudes#if F.robust != none [ (robust loss: #F.robust)]. Bench quantities:
   #F.bench.map(b => [#b.name = #b.value#if b.estimated [ ± #b.u_k2] #unit(b.unit) (#if b.estimated [estimated, U k=2] else [given])]).join("; ").]
  parbreak()
}
#triad-block("Magnetometer", R.magnetometer)
#if "accelerometer" in R { triad-block("Accelerometer", R.accelerometer) }

= Plots
#{
  let A = V.attitudes
  let FR = C.fit.residuals
  grid(columns: (1fr, 1fr), row-gutter: 2mm,
    chart(title: "Azimuth error before correction", unit: "deg", wd: 66mm, ht: 30mm,
      series: ((name: "before", color: before-col, kind: "line", ys: A.map(a => f(a.before.azimuth))),)),
    chart(title: "Azimuth error after correction", unit: "deg", wd: 66mm, ht: 30mm,
      band: float(V.specification.azimuth_deg),
      series: ((name: "after", color: after-col, kind: "line", ys: A.map(a => f(a.after.azimuth))),)),
    chart(title: "Magnetometer fit residual |M(raw − o) − B|", unit: unit(R.magnetometer.unit), wd: 66mm, ht: 22mm,
      xlabel: "fitted attitude",
      series: ((name: "residual", color: ink, kind: "bar", ys: FR.map(a => f(a.mag))),)),
    if "accelerometer" in R {
      chart(title: "Accelerometer fit residual |M(raw − o) − g|", unit: unit(R.accelerometer.unit), wd: 66mm, ht: 22mm,
        xlabel: "fitted attitude",
        series: ((name: "residual", color: ink, kind: "bar", ys: FR.map(a => f(a.acc))),))
    },
  )
}

// ---------------------------------------------------------------- temperature model
#let pname(n) = n.replace("_", " ")
#let elname(e, p) = {
  let base = if e.starts-with("K_") [K#sub(e.slice(2))] else [o#sub(e.slice(7))]
  if p == "0" { base } else if p == "1" [#base · ΔT] else [#base · ΔT#super(p)]
}
#let tri-name(k) = if k == "magnetometer" { "Magnetometer" } else { "Accelerometer" }
#let pm(q) = [#q.value ± #q.u_k2]
#if TM != none {
  pagebreak()
  [= Temperature model]
  kv(
    ([Reference temperature], [T#sub[ref] = #TM.t_ref_c °C; ΔT = T − T#sub[ref], T the probe's own temperature reading]),
    ([Validity range], [#TM.valid_c.min °C to #TM.valid_c.max °C (the probe temperatures fitted; a reading outside it is flagged, never silently extrapolated)]),
    ([Model], [every element of K and o in raw = K v + o is a polynomial in ΔT, fitted jointly over all readings of all plateaus; the tool applies v = K(T)#super[−1] (raw − o(T))]),
    ([Degrees], [#TM.triads.pairs().map(((k, t)) => [#tri-name(k): offset #t.degrees.offset, sensitivity #t.degrees.sensitivity, misalignment #t.degrees.misalignment]).join([; ])]),
    ([How chosen], [#TM.degree_choice.text]),
    ..if TM.at("channel_lag", default: none) != none {
      let L = TM.channel_lag
      let u = if not L.estimated [given, not estimated] else if L.u_k2_s == none [estimated; U not determined by the readings] else [estimated; U = #L.u_k2_s s (k=2)]
      (([Temperature channel lag], [τ = #L.tau_s s (#u): each reading's temperature is taken as the probe's reading + τ · its rate of change (slope over #L.smooth_s s), the sensors' temperature while the chamber ramps]),)
    } else { () },
  )
  [= Coefficients of the temperature model (U is the expanded uncertainty, k=2)]
  {
    set text(size: 6.5pt)
    set table(inset: (x: 3pt, y: 1.2pt))
    grid(columns: TM.triads.len() * (1fr,), column-gutter: 4mm,
      ..TM.triads.pairs().map(((k, t)) => [
        #text(weight: "bold", size: 7.5pt)[#tri-name(k)]
        #table(columns: (auto, 1fr, 1fr, auto), align: (left, right, right, left),
          hdr[term][value][U (k=2)][unit],
          ..t.coefficients.map(c => (elname(c.element, c.power), text(font: "DejaVu Sans Mono", size: 6.5pt, c.value), c.u_k2, unit(c.unit))).flatten())
      ]))
  }
  if TM.triads.values().any(t => t.selection.len() > 0) {
    text(size: 7pt)[Degrees compared (BIC, lower is better): #TM.triads.pairs().filter(((k, t)) => t.selection.len() > 0).map(((k, t)) => [#tri-name(k): #t.selection.map(r => [#r.degrees.offset,#r.degrees.sensitivity,#r.degrees.misalignment → #r.bic]).join(", ")]).join([; ])]
  }

  [= Parameters at each plateau temperature (value ± U, k=2)]
  {
    set text(size: 6.5pt)
    set table(inset: (x: 3pt, y: 1.2pt))
    let P = TM.parameters_at
    if P.len() == 0 [No plateau temperatures recorded.]
    for (k, t) in TM.triads.pairs().filter(_ => P.len() > 0) {
      let names = P.first().triads.at(k).map(q => q.name)
      block(breakable: false)[
        #text(weight: "bold", size: 7.5pt)[#tri-name(k)]
        #table(columns: (auto, auto) + P.len() * (1fr,), align: (left, left) + P.len() * (right,),
          hdr(..([parameter], [unit]), ..P.map(a => [#a.temp_c °C (#a.role)#if not a.in_range [, outside the range]])),
          ..names.enumerate().map(((i, n)) => (
            pname(n), unit(P.first().triads.at(k).at(i).unit),
            ..P.map(a => pm(a.triads.at(k).at(i))),
          )).flatten())
      ]
    }
  }

  [= Decision per plateau]
  {
    set text(size: 7pt)
    let D = TM.decisions
    if D.len() == 0 [
      The stored fit made no per-plateau decision (fitted before magbench decided per
      plateau); the verdict is that of the verification attitudes alone.
    ] else {
      table(columns: (auto, auto, auto, auto, auto, 1fr), align: (right, right, left, right, center, left),
        hdr[setpoint / °C][mean / °C][role][attitudes][verdict][worst finding; checks (max |error| / limit)],
        ..D.map(d => (
          d.setpoint_c, d.mean_temp_c, d.role, d.n_attitudes,
          if d.verdict == "PASS" { text(fill: pass-col)[PASS] } else { text(fill: fail-col, weight: "bold", d.verdict) },
          [#if d.worst_finding != none [#d.worst_finding \ ]#d.checks.map(c => [#c.quantity #s(c.max_abs) / #c.limit #c.unit #if c.ok [ok] else [*not ok*]]).join("; ")],
        )).flatten())
    }
    text(size: 7pt)[#TM.decision_rule Certificate verdict: *#V.verdict*.]
  }

  [= Per-plateau diagnostics]
  {
    set text(size: 7pt)
    table(columns: (auto, auto, auto, auto) + TM.triads.len() * (1fr,) + (2fr,),
      align: (right, right, right, right) + TM.triads.len() * (right,) + (left,),
      hdr(..([mean / °C], [range / °C], [readings], [attitudes]),
        ..TM.triads.keys().map(k => [#tri-name(k) residual RMS]), [plateau fitted alone]),
      ..TM.plateaus.map(p => (
        p.mean_c, [#p.min_c … #p.max_c], p.n_readings, p.n_attitudes,
        ..TM.triads.pairs().map(((k, t)) => [#s(p.residual_rms.at(k, default: none)) #unit(t.unit)]),
        if p.error != none { p.error } else { [fitted (points in the plots below)] },
      )).flatten())
  }

  [= Residual against temperature]
  if TM.plateaus.len() > 0 {
    let xs = TM.plateaus.map(p => float(p.mean_c))
    grid(columns: TM.triads.len() * (1fr,),
      ..TM.triads.pairs().map(((k, t)) => xychart(
        title: tri-name(k) + " joint-model residual RMS per plateau", unit: unit(t.unit),
        wd: 62mm, ht: 24mm,
        series: ((name: "residual RMS", color: ink, kind: "points", xs: xs,
          ys: TM.plateaus.map(p => f(p.residual_rms.at(k, default: none)))),))))
  }
  [= Parameters against temperature (model: line, U band k=2; squares: each plateau fitted alone)]
  for (k, t) in TM.triads.pairs() {
    text(weight: "bold", size: 8pt)[#tri-name(k)]
    let cv = t.curve
    let xs = cv.temp_c.map(float)
    grid(columns: (1fr, 1fr, 1fr, 1fr), row-gutter: 0.5mm,
      ..cv.parameters.enumerate().map(((i, q)) => {
        let ys = q.value.map(float)
        let us = q.u_k2.map(float)
        let alone = TM.plateaus.filter(p => k in p.alone)
        xychart(title: pname(q.name), unit: unit(q.unit), wd: 26mm, ht: 15mm, legend: false,
          band: (xs: xs, lo: ys.zip(us).map(((y, u)) => y - u), hi: ys.zip(us).map(((y, u)) => y + u)),
          series: (
            (name: "model", color: after-col, kind: "line", xs: xs, ys: ys),
            (name: "plateau alone", color: before-col, kind: "points",
              xs: alone.map(p => float(p.mean_c)), ys: alone.map(p => float(p.alone.at(k).at(i).value))),
          ))
      }))
  }
}

// ---------------------------------------------------------------- field disturbances
#if FV != none and FV.disturbed.n_readings != "0" {
  [= Field disturbances (readings taken while the field changed faster than #FV.rate_limit_nt_per_s nT/s)]
  table(columns: (auto, 1fr, 1fr, auto, auto), align: (right, left, left, right, right),
    hdr[no.][from][to][readings][largest rate / nT/s],
    ..FV.disturbed.spans.enumerate().map(((i, d)) => (
      str(i + 1), d.start, d.end, d.n_readings, d.max_rate_nt_per_s,
    )).flatten(),
  )
  let U = FV.undisturbed_verification
  [Verification without the disturbed readings: #FV.undisturbed_note.]
  if U != none {
    let S = V.summary
    let S2 = U.summary
    let rows = (
      ("azimuth", [azimuth error / °]), ("zenith", [zenith-angle error / °]),
      ("toolface", [toolface error / °]), ("total_field", [total-field error / nT]),
      ("dip", [dip error / °]),
    )
    table(columns: (auto, 1fr, 1fr, 1fr, 1fr), align: (left, right, right, right, right),
      hdr[after correction][all: RMS][all: max][undisturbed: RMS][undisturbed: max],
      ..rows.map(((k, label)) => (
        label, s(S.after.at(k).rms), s(S.after.at(k).max),
        s(S2.after.at(k).rms), s(S2.after.at(k).max),
      )).flatten(),
    )
    [Undisturbed verification over #U.n_attitudes attitudes: *#U.verdict* (a check beside the certified verdict, which stands).]
  }
}

// ---------------------------------------------------------------- page 3: per attitude
#pagebreak()
= Verification per attitude (errors in degrees, ΔT in nT; U is the expanded uncertainty, k=2)
#text(size: 8pt)[Verified on #V.basis.]
#{
  // Up to 36 attitudes at 7 pt; a longer verification set is set smaller to stay on page 3.
  let n = V.attitudes.len()
  set text(size: if n > 36 { 5.6pt } else { 7pt })
  set table(inset: (x: 3pt, y: if n > 36 { 1.0pt } else { 1.6pt }))
  show table.cell.where(y: 0): strong
  show table.cell.where(y: 1): strong
  table(
    columns: (auto, auto, auto, auto, 1fr, 1fr, 1fr, 1fr, 1fr, 1fr, 1fr, 1fr, auto, auto),
    align: (right, right, right, right, right, right, right, right, right, right, right, right, right, center),
    table.header(
      table.cell(rowspan: 2)[no.], table.cell(colspan: 3)[attitude / °],
      table.cell(colspan: 2)[azimuth error], table.cell(colspan: 2)[zenith error],
      table.cell(colspan: 2)[toolface error], table.cell(rowspan: 2)[ΔT / nT after],
      table.cell(rowspan: 2)[dip error after], table.cell(rowspan: 2)[U az], table.cell(rowspan: 2)[result],
      [α], [θ], [φ], [before], [after], [before], [after], [before], [after],
    ),
    ..V.attitudes.map(a => (
      a.id, a.alpha_deg, a.theta_deg, a.phi_deg,
      s(a.before.azimuth), s(a.after.azimuth), s(a.before.zenith), s(a.after.zenith),
      s(a.before.toolface), s(a.after.toolface), s(a.after.total_field), s(a.after.dip), s(a.u_k2.azimuth),
      if a.pass { text(fill: pass-col)[pass] } else { text(fill: fail-col, weight: "bold")[FAIL] },
    )).flatten(),
  )
}
#text(size: 7.5pt)[Error = probe reading minus turntable reference. "—": undefined at this attitude (azimuth and toolface at zenith angle 0).]

= Revision history of this session's fits
#table(columns: (auto, auto, 1fr, auto, auto), align: (right, left, left, right, right),
  hdr[rev.][created][note][mag. RMS][acc. RMS],
  ..C.revisions.map(r => (
    if r.revision == C.certificate.fit_revision [*#r.revision* (certified)] else [#r.revision],
    r.created, r.note, s(r.at("mag_residual_rms", default: none)), s(r.at("acc_residual_rms", default: none)),
  )).flatten(),
)

= Integrity
#kv(
  ([Raw-data SHA-256], text(font: "DejaVu Sans Mono", size: 7pt, C.digests.raw_data)),
  ([Content SHA-256], text(font: "DejaVu Sans Mono", size: 7pt, C.digests.content)),
  ([How to check], [`magbench verify` recomputes both from the session database and the JSON certificate that accompanies this PDF. #C.digests.raw_data_method]),
  ([Software], [#C.software.name #C.software.version]),
)

