// The episode list's filters: each <select data-filter="KEY"> keeps the rows whose data-KEY equals its value
// ("all" keeps every row). The choice lives in the address (#task=rotate&outcome=success), so a link elsewhere
// (a task of the table above, a sweep's cell) opens the list filtered.
(function () {
  "use strict";
  const selects = Array.from(document.querySelectorAll("select[data-filter]"));
  const rows = Array.from(document.querySelectorAll("#episodes tbody tr"));
  const shown = document.getElementById("shown");

  function fromAddress() {
    const wanted = new URLSearchParams(window.location.hash.slice(1));
    for (const select of selects) {
      const value = wanted.get(select.dataset.filter) || "";
      select.value = Array.from(select.options).some((o) => o.value === value) ? value : "";
    }
    apply();
  }

  function apply() {
    let count = 0;
    for (const row of rows) {
      const keep = selects.every((s) => !s.value || row.dataset[s.dataset.filter] === s.value);
      row.hidden = !keep;
      count += keep ? 1 : 0;
    }
    shown.textContent = String(count);
  }

  for (const select of selects) {
    select.addEventListener("change", () => {
      const chosen = new URLSearchParams();
      for (const s of selects) {
        if (s.value) chosen.set(s.dataset.filter, s.value);
      }
      window.location.hash = chosen.toString();  // hashchange applies it
      apply();
    });
  }
  window.addEventListener("hashchange", fromAddress);
  fromAddress();
})();
