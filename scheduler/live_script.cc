// The inline script that keeps the index and run pages current: it polls the
// JSON API the page was rendered from (body data-api, every data-refresh
// seconds) and rewrites the live parts in place (counts, progress, job states
// and workers, the running jobs, on the index the rows of new runs), so the
// reader keeps their scroll position and nothing reloads. The page is complete without it; <noscript> keeps the
// old reload for browsers with scripts off. Text goes in through
// textContent, never as markup, so nothing from the API is interpreted.
#include "scheduler/web_page.h"

namespace fleetcal::scheduler::web {

namespace {

const char kScript[] = R"JS(
(function () {
  var body = document.body, api = body.dataset.api, every = 1000 * (+body.dataset.refresh || 2);
  var STATES = ["pending", "queued", "running", "succeeded", "failed", "cancelled"];
  var BAR_ORDER = ["succeeded", "failed", "cancelled", "running", "queued", "pending"];
  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }
  function badge(state) { return el("span", "st " + state, state); }
  function setChildren(node, kids) {
    if (!node) return;
    while (node.firstChild) node.removeChild(node.firstChild);
    kids.forEach(function (k) { node.appendChild(k); });
  }
  function countsText(c) {
    var kids = [];
    STATES.forEach(function (s) {
      if (!c[s]) return;
      if (kids.length) kids.push(document.createTextNode(" "));
      kids.push(el("span", "count-" + s, s + "=" + c[s]));
    });
    return kids.length ? kids : [document.createTextNode("-")];
  }
  function countsBar(c) {
    var total = 0, title = "";
    STATES.forEach(function (s) { total += c[s] || 0; if (c[s]) title += s + " " + c[s] + " "; });
    var bar = el("div", "bar");
    bar.title = title;
    BAR_ORDER.forEach(function (s) {
      if (!c[s]) return;
      var seg = el("span", s);
      seg.style.width = (100 * c[s] / total).toFixed(2) + "%";
      bar.appendChild(seg);
    });
    return bar;
  }
  function stageText(j) {
    if (j.stage !== undefined) return j.stage + " " + Math.round(100 * (j.progress || 0)) + "%";
    var e = typeof j.error === "string" ? j.error : "";
    return e.length > 120 ? e.substr(0, 120) + "..." : e;
  }
  function cell(row, cls) { return row.querySelector("td." + cls); }
  function updateRun(d) {
    setChildren(document.getElementById("run-state"), [badge(d.state)]);
    setChildren(document.getElementById("counts-bar"), [countsBar(d.counts)]);
    setChildren(document.getElementById("counts-text"), countsText(d.counts));
    d.jobs.forEach(function (j) {
      var row = document.querySelector('tr.job[data-job="' + CSS.escape(j.id) + '"]');
      if (!row) return;
      row.dataset.state = j.state;
      setChildren(cell(row, "state"), [badge(j.state)]);
      cell(row, "attempt").textContent = j.attempt;
      cell(row, "worker").textContent = j.worker || "";
      cell(row, "stage").textContent = stageText(j);
    });
    return d.state === "active";
  }
  function utc(ms) { return ms > 0 ? new Date(ms).toISOString().slice(0, 19).replace("T", " ") + " UTC" : ""; }
  // A run's row as the server renders it; the live cells are filled by updateIndex.
  function runRow(r) {
    var tr = el("tr", "run"), a = el("a", "", r.run), first = el("td");
    tr.dataset.run = r.run;
    a.href = "/runs/" + encodeURIComponent(r.run);
    first.appendChild(a);
    [first, el("td", "", r.tag), el("td", "", utc(r.created)), el("td", "state"), el("td", "progress"),
     el("td", "counts")].forEach(function (td) { tr.appendChild(td); });
    return tr;
  }
  // The rows follow the API's list (newest first): existing rows are updated
  // where they stand, rows of new runs are inserted, and only rows that fell
  // off the list are removed, so a reader's selection survives.
  function updateIndex(d) {
    var rows = document.getElementById("run-rows"), keep = {};
    d.runs.forEach(function (r, i) {
      var row = rows && rows.querySelector('tr.run[data-run="' + CSS.escape(r.run) + '"]');
      if (!rows) return;
      if (!row) row = runRow(r);
      if (rows.children[i] !== row) rows.insertBefore(row, rows.children[i] || null);
      keep[r.run] = true;
      var c = r.counts, done = (c.succeeded || 0) + (c.failed || 0) + (c.cancelled || 0);
      setChildren(cell(row, "state"), [badge(r.state)]);
      setChildren(cell(row, "progress"), [countsBar(c), el("small", "", done + "/" + r.jobs_total)]);
      setChildren(cell(row, "counts"), countsText(c));
    });
    if (rows) {
      Array.prototype.slice.call(rows.children).forEach(function (row) {
        if (!keep[row.dataset.run]) rows.removeChild(row);
      });
    }
    var none = document.getElementById("no-runs");
    if (none) none.hidden = d.runs.length > 0;
    var summary = document.getElementById("live-summary");
    if (summary) summary.textContent = d.running.length + " jobs running, " + d.ready + " ready to dispatch";
    var running = document.getElementById("running-jobs");
    if (running) {
      setChildren(running, d.running.map(function (j) {
        var tr = el("tr", "job"), a = el("a", "", j.id);
        tr.dataset.job = j.id;
        a.href = "/jobs/" + encodeURIComponent(j.id);
        var first = el("td");
        first.appendChild(a);
        tr.appendChild(first);
        [j.kind, j.worker, j.attempt, stageText(j)].forEach(function (t) { tr.appendChild(el("td", "", t)); });
        return tr;
      }));
    }
    return true;
  }
  var update = body.dataset.page === "run" ? updateRun : updateIndex;
  function tick() {
    fetch(api, {cache: "no-store"})
      .then(function (r) { if (!r.ok) throw new Error("HTTP " + r.status); return r.json(); })
      .then(function (d) {
        var more = update(d);
        body.dataset.updates = (+body.dataset.updates || 0) + 1;
        if (more) setTimeout(tick, every);
      })
      .catch(function () { setTimeout(tick, every); });
  }
  setTimeout(tick, every);
})();
)JS";

}  // namespace

std::string LiveScript() { return std::string("<script>") + kScript + "</script>"; }

}  // namespace fleetcal::scheduler::web
