// The live page: renders each frame pushed by the server over Server-Sent Events.
// Every live figure is an element with data-metric="KEY", KEY being its key in the run's --json summary.
"use strict";
(function () {
  var $ = function (id) { return document.getElementById(id); };
  var shownVersion = -1;
  window.foodvisionFrames = 0;   // frames received over the live stream (read by tools and tests)

  function fmt(v, kind) {
    if (v === null || v === undefined) { return "\u2013"; }
    if (typeof v !== "number") { return String(v); }
    if (kind === "count" && Number.isInteger(v)) { return String(v); }
    if (Number.isInteger(v)) { return String(v); }
    return Number(v.toPrecision(4)).toString();
  }

  function row(tbody, key, label, value, kind) {
    var id = "m-" + key.replace(/[^A-Za-z0-9_]/g, "_");
    var td = document.getElementById(id);
    if (!td) {
      var tr = document.createElement("tr");
      var th = document.createElement("td");
      th.textContent = label;
      td = document.createElement("td");
      td.className = "v";
      td.id = id;
      td.setAttribute("data-metric", key);
      tr.appendChild(th);
      tr.appendChild(td);
      tbody.appendChild(tr);
    }
    td.textContent = fmt(value, kind);
    td.setAttribute("data-value", value === null || value === undefined ? "" : String(value));
  }

  function histogram(lat) {
    var box = $("latency");
    var max = Math.max.apply(null, lat.counts.concat([1]));
    box.textContent = "";
    lat.counts.forEach(function (c, i) {
      var bar = document.createElement("div");
      bar.className = "bar";
      bar.style.height = (100 * c / max) + "%";
      bar.title = (i < lat.bounds.length ? "\u2264 " + lat.bounds[i] : "> " + lat.bounds[lat.bounds.length - 1]) + ": " + c;
      bar.setAttribute("data-count", String(c));
      var s = document.createElement("span");
      s.textContent = i < lat.bounds.length ? String(lat.bounds[i]) : "more";
      bar.appendChild(s);
      box.appendChild(bar);
    });
    $("latency-title").textContent = "Histogram: " + lat.label;
  }

  function assets(a) {
    var dl = $("assets");
    dl.textContent = "";
    ["model", "calibration"].forEach(function (k) {
      if (!a[k]) { return; }
      var dt = document.createElement("dt");
      dt.textContent = k;
      var dd = document.createElement("dd");
      var parts = [a[k].name || "", a[k].sha256 ? "sha256 " + a[k].sha256.slice(0, 16) + "\u2026" : "", a[k].date || ""];
      dd.textContent = parts.filter(Boolean).join(" \u00b7 ") + " ";
      dd.setAttribute("data-sha256", a[k].sha256 || "");
      if (a[k].report) {
        var link = document.createElement("a");
        link.href = a[k].report;
        link.textContent = "report";
        dd.appendChild(link);
      }
      dl.appendChild(dt);
      dl.appendChild(dd);
    });
  }

  function caption(r) {
    if (r.line === "walnut") {
      return "#" + r.id + " " + r.reason + " \u00b7 score " + (r.score === null ? "\u2013" : r.score.toFixed(3)) +
        " \u00b7 nozzles " + (r.nozzles ? r.nozzles[0] + "\u2013" + r.nozzles[1] : "none") + " \u00b7 tick " + r.tick;
    }
    return "product " + r.id + " \u00b7 ticks " + r.ticks[0] + "\u2013" + r.ticks[1] + " \u00b7 " +
      (r.reasons || []).join("; ") + (r.detections && r.detections.length ? " \u00b7 score " +
      Math.max.apply(null, r.detections.map(function (d) { return d.score || 0; })).toFixed(2) : "");
  }

  function rejects(list) {
    var box = $("rejects");
    var want = list.map(function (r) { return r.image; }).join("|");
    if (box.getAttribute("data-keys") === want) { return; }
    box.setAttribute("data-keys", want);
    box.textContent = "";
    list.slice().reverse().forEach(function (r) {
      var d = document.createElement("figure");
      d.className = "reject";
      var img = document.createElement("img");
      img.src = r.image;
      if (r.line === "walnut") { img.className = "small"; }   // crops at their own pixels: enlarge
      img.alt = "reject " + r.id;
      var c = document.createElement("figcaption");
      c.textContent = caption(r);
      d.appendChild(img);
      d.appendChild(c);
      box.appendChild(d);
    });
  }

  function render(f) {
    if (f.version === shownVersion) { return; }
    shownVersion = f.version;
    document.body.setAttribute("data-version", String(f.version));
    document.body.setAttribute("data-finished", f.finished ? "true" : "false");
    $("line").textContent = (f.line || "no") + " line";
    $("run_id").textContent = f.run_id || "-";
    var st = $("state");
    st.textContent = f.state + (f.state_reason ? ": " + f.state_reason : "");
    st.className = "state " + f.state;
    st.setAttribute("data-state", f.state);
    $("tick").textContent = fmt(f.position.tick, "count");
    $("n_ticks").textContent = f.position.n_ticks ? " / " + f.position.n_ticks : "";
    var tb = $("figures").tBodies[0];
    f.labels.forEach(function (l) { row(tb, l[0], l[1], f.figures[l[0]], l[2]); });
    var rb = $("reasons").tBodies[0];
    Object.keys(f.figures).filter(function (k) { return k.indexOf("reject_reasons.") === 0; }).sort()
      .forEach(function (k) { row(rb, k, k.slice(15), f.figures[k], "count"); });
    histogram(f.latency);
    assets(f.assets || {});
    $("threshold").textContent = fmt(f.threshold, "rate");
    $("threshold-box").hidden = f.threshold === null || f.threshold === undefined;
    $("dropped").textContent = String(f.channel.dropped);
    $("offered").textContent = String(f.channel.offered);
    if (f.strip) { $("strip-box").hidden = false; $("strip").src = f.strip; }
    rejects(f.rejects || []);
  }

  function connect() {
    var es = new EventSource("events");
    es.addEventListener("frame", function (e) { window.foodvisionFrames += 1; render(JSON.parse(e.data)); });
    es.onopen = function () { $("conn").textContent = "live"; };
    es.onerror = function () { $("conn").textContent = "reconnecting\u2026"; };
  }
  fetch("state.json").then(function (r) { return r.json(); }).then(render).catch(function () {});
  connect();
}());
