// MathJax 2, shipped with the site (docs/hooks.py): TeX between \( \) or $ $ (inline) and
// \[ \] or $$ $$ (display), as pymdownx.arithmatex and the notebook pages write it; typeset
// again after each instant navigation.
window.MathJax = {
  tex2jax: {inlineMath: [["$", "$"], ["\\(", "\\)"]], displayMath: [["$$", "$$"], ["\\[", "\\]"]],
            processEscapes: true, processEnvironments: true},
  // the package ships the STIX web fonts only
  "HTML-CSS": {availableFonts: [], preferredFont: null, imageFont: null, webFont: "STIX-Web"},
  SVG: {font: "STIX-Web"},
  showProcessingMessages: false,
  messageStyle: "none"
};
document$.subscribe(() => {
  if (window.MathJax && MathJax.Hub) { MathJax.Hub.Queue(["Typeset", MathJax.Hub]); }
});
