"""`mvpdata browse`: a static site of what mvpdata makes (stores, runs, evaluations, studies),
opened from disk in any browser: `html` (the page frame, tables, pictures, 3D plots), `pages`
(one builder per kind of thing) and `browse` (kinds found, pages written, the index)."""
