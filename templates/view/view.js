// Sorting and filtering of the item table (runs/RUN/index.html). Without JavaScript the
// table is complete and in its written order.
(function () {
  "use strict";
  var table = document.getElementById("items");
  if (!table) return;
  var body = table.tBodies[0];
  var rows = Array.prototype.slice.call(body.rows);
  var byId = function (id) { return document.getElementById(id); };
  var controls = ["filter-text", "filter-category", "filter-bucket", "filter-status",
                  "filter-parse", "filter-f1-max"];

  function apply() {
    var text = byId("filter-text").value.trim().toLowerCase();
    var category = byId("filter-category").value;
    var bucket = byId("filter-bucket").value;
    var status = byId("filter-status").value;
    var parse = byId("filter-parse").value;
    var f1Text = byId("filter-f1-max").value;
    var f1Max = f1Text === "" ? null : parseFloat(f1Text);
    var shown = 0;
    rows.forEach(function (row) {
      var d = row.dataset;
      var ok = (text === "" || (d.item + " " + d.config).toLowerCase().indexOf(text) >= 0) &&
               (category === "" || d.category === category) &&
               (bucket === "" || d.bucket === bucket) &&
               (status === "" || d.status === status) &&
               (parse === "" || d.parse === parse) &&
               (f1Max === null || isNaN(f1Max) || parseFloat(d.f1) <= f1Max);
      row.hidden = !ok;
      if (ok) shown += 1;
    });
    byId("shown-count").textContent = String(shown);
  }

  controls.forEach(function (id) {
    var el = byId(id);
    if (el) { el.addEventListener("input", apply); el.addEventListener("change", apply); }
  });

  Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th) {
    var key = th.getAttribute("data-sort");
    if (!key) return;
    var numeric = th.getAttribute("data-type") === "number";
    th.addEventListener("click", function () {
      var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
      Array.prototype.forEach.call(table.tHead.rows[0].cells, function (c) {
        c.removeAttribute("aria-sort");
      });
      th.setAttribute("aria-sort", dir === 1 ? "ascending" : "descending");
      rows.sort(function (a, b) {
        var x = a.dataset[key], y = b.dataset[key];
        var c = numeric ? parseFloat(x) - parseFloat(y) : x.localeCompare(y);
        if (c === 0) c = a.dataset.item.localeCompare(b.dataset.item);
        return dir * c;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
  apply();
})();
