"""The report layer: paper Table I (:mod:`.table1`) and the targets (:mod:`.targets`) from
the evaluated variants (:mod:`.evaluations`), Table II of the trained heuristics
(:mod:`.table2`), bar charts (:mod:`.plots`), example drives (:mod:`.examples`, drawn by
:mod:`.drives`), the Markdown and HTML documents (:mod:`.document`, assembled by
:mod:`.build`), the generated blocks of committed documents (:mod:`.publish`) and the
benchmarks' block (:mod:`.benchmarks`)."""
