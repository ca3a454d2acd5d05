# placeholder: filled in by the owner of fit/
