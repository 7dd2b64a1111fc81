// ccm check report: the findings are plain HTML; this adds a filter and the
// n / p keys to step through them. window.ccmReport is its state, for tests.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("ccm-data").textContent);
  const findings = Array.from(document.querySelectorAll(".finding"));
  const filter = document.getElementById("filter");
  const shown = document.getElementById("shown");
  function apply() {
    const q = filter ? filter.value.trim().toLowerCase() : "";
    let n = 0;
    for (const f of findings) {
      const text = (f.dataset.group + " frame " + f.dataset.frame).toLowerCase();
      const on = !q || text.includes(q);
      f.style.display = on ? "" : "none";
      if (on) n++;
    }
    if (shown) shown.textContent = `${n} of ${findings.length} shown`;
    window.ccmReport.visible = n;
  }
  let at = -1;
  document.addEventListener("keydown", (ev) => {
    if (ev.target && ev.target.tagName === "INPUT") return;
    const visible = findings.filter((f) => f.style.display !== "none");
    if (!visible.length) return;
    if (ev.key === "n") at = Math.min(at + 1, visible.length - 1);
    else if (ev.key === "p") at = Math.max(at - 1, 0);
    else return;
    visible[at].scrollIntoView({ block: "start" });
  });
  window.ccmReport = { data: D, findings: findings.length, visible: findings.length, ready: false };
  if (filter) filter.addEventListener("input", apply);
  apply();
  window.ccmReport.ready = true;
})();
