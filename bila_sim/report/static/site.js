// bila-sim browse: filters and counts of the index, highlights of an episode page, sortable tables.
// Text from the data is only ever set with textContent.
(function () {
  "use strict";

  function indexPage() {
    const blob = document.getElementById("site-data");
    if (!blob) return;
    const episodes = JSON.parse(blob.textContent).episodes;
    const cards = new Map();
    document.querySelectorAll(".card[data-episode]").forEach(function (c) { cards.set(c.dataset.episode, c); });
    const selects = Array.from(document.querySelectorAll("select[data-filter]"));
    const search = document.getElementById("search");
    const count = document.getElementById("count");
    function has(e, key, value) {
      const v = e.facets[key];
      if (!value) return true;
      return Array.isArray(v) ? v.indexOf(value) >= 0 : v === value;
    }
    function words() { return search.value.toLowerCase().split(/\s+/).filter(Boolean); }
    function textOk(e, ws) { return ws.every(function (w) { return e.text.indexOf(w) >= 0; }); }
    function apply() {
      const ws = words();
      const active = selects.map(function (s) { return [s.dataset.filter, s.value]; });
      let shown = 0;
      episodes.forEach(function (e) {
        const ok = textOk(e, ws) && active.every(function (a) { return has(e, a[0], a[1]); });
        const card = cards.get(String(e.index));
        if (card) card.hidden = !ok;
        if (ok) shown += 1;
      });
      count.textContent = shown + " of " + episodes.length + " episodes";
      selects.forEach(function (s) {
        const others = active.filter(function (a) { return a[0] !== s.dataset.filter; });
        const base = episodes.filter(function (e) {
          return textOk(e, ws) && others.every(function (a) { return has(e, a[0], a[1]); });
        });
        Array.from(s.options).forEach(function (o) {
          const n = base.filter(function (e) { return has(e, s.dataset.filter, o.value); }).length;
          o.textContent = o.dataset.label + " (" + n + ")";
        });
      });
      const state = new URLSearchParams();
      active.forEach(function (a) { if (a[1]) state.set(a[0], a[1]); });
      if (search.value) state.set("q", search.value);
      const hash = state.toString();
      if (("#" + hash) !== location.hash && !(hash === "" && location.hash === "")) {
        history.replaceState(null, "", hash ? "#" + hash : location.pathname + location.search);
      }
    }
    const initial = new URLSearchParams(location.hash.slice(1));
    selects.forEach(function (s) {
      const v = initial.get(s.dataset.filter);
      if (v && Array.from(s.options).some(function (o) { return o.value === v; })) s.value = v;
      s.addEventListener("change", apply);
    });
    if (initial.get("q")) search.value = initial.get("q");
    search.addEventListener("input", apply);
    document.getElementById("reset").addEventListener("click", function () { setTimeout(apply, 0); });
    apply();
  }

  function episodePage() {
    document.querySelectorAll("[data-stated]").forEach(function (li) {
      const stated = li.dataset.stated.split(" ").filter(Boolean);
      function mark(on) {
        stated.forEach(function (i) {
          document.querySelectorAll('[data-outcome="' + i + '"]').forEach(function (el) {
            el.classList.toggle("lit", on);
          });
        });
      }
      li.addEventListener("mouseenter", function () { mark(true); });
      li.addEventListener("mouseleave", function () { mark(false); });
    });
  }

  function sortableTables() {
    document.querySelectorAll("table.sortable").forEach(function (table) {
      const heads = Array.from(table.querySelectorAll("th"));
      heads.forEach(function (th, col) {
        if (!th.dataset.sort && !th.textContent) return;
        th.addEventListener("click", function () {
          const asc = !th.classList.contains("sorted-asc");
          heads.forEach(function (h) { h.classList.remove("sorted-asc", "sorted-desc"); });
          th.classList.add(asc ? "sorted-asc" : "sorted-desc");
          const body = table.tBodies[0];
          const rows = Array.from(body.rows);
          function key(row) {
            const cell = row.cells[col];
            if (th.dataset.sort === "num") {
              const v = parseFloat(cell.dataset.value);
              return isNaN(v) ? Infinity : v;
            }
            return cell.textContent.toLowerCase();
          }
          rows.sort(function (a, b) {
            const x = key(a), y = key(b);
            return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1);
          });
          rows.forEach(function (r) { body.appendChild(r); });
        });
      });
    });
  }

  indexPage();
  episodePage();
  sortableTables();
})();
