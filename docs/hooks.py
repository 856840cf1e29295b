import re

_ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|exc|obj):<code>~?")

def on_page_content(html, page, config, files):
    return _ROLE.sub("<code>", html)
