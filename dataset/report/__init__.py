"""Self-contained HTML reports a curator opens in a browser: one for a curated dataset
(``dataset_page``), one for a session file (``session_page``).

Pages are built from plain sections (``html``) with matplotlib plots inlined as PNG
(``figures``); session files are read only through ``sessions``. Import the submodule you need;
this package imports nothing heavy by itself.
"""
